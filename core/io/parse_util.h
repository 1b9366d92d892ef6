// Bounds-checked helpers shared by the hand-written parsers (internal to core/io). Every
// failure throws FormatError naming the file and where in it the problem is, so a truncated or
// hostile file can never read past its end, allocate without limit or loop forever.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "core/base/error.h"

namespace resectar::io::internal {

// Sequential little/big-endian reader over a byte buffer.
class ByteReader {
 public:
  ByteReader(std::string_view bytes, std::string source, bool big_endian = false)
      : bytes_(bytes), source_(std::move(source)), big_endian_(big_endian) {}

  std::size_t offset() const { return offset_; }
  std::size_t remaining() const { return bytes_.size() - offset_; }
  void Seek(std::size_t offset) {
    if (offset > bytes_.size()) Fail("offset " + std::to_string(offset) + " is past the end");
    offset_ = offset;
  }
  void Skip(std::size_t n) { Require(n, "data"); offset_ += n; }

  template <typename T>
  T Read(const char* what) {
    static_assert(std::is_arithmetic_v<T>);
    Require(sizeof(T), what);
    unsigned char raw[sizeof(T)];
    std::memcpy(raw, bytes_.data() + offset_, sizeof(T));
    if (big_endian_) {
      for (std::size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(raw[i], raw[sizeof(T) - 1 - i]);
    }
    T value;
    std::memcpy(&value, raw, sizeof(T));
    offset_ += sizeof(T);
    return value;
  }

  // A NUL-terminated string of at most max_length bytes.
  std::string ReadCString(const char* what, std::size_t max_length = 4096) {
    const std::size_t end = bytes_.find('\0', offset_);
    if (end == std::string_view::npos) Fail(std::string("unterminated ") + what);
    if (end - offset_ > max_length) Fail(std::string(what) + " is implausibly long");
    std::string s(bytes_.substr(offset_, end - offset_));
    offset_ = end + 1;
    return s;
  }

  // Throws unless `count` records of at least `min_record_bytes` each can still follow; call it
  // before reserving memory for a count read from the file.
  void RequireCount(std::uint64_t count, std::size_t min_record_bytes, const char* what) {
    if (min_record_bytes > 0 && count > remaining() / min_record_bytes) {
      Fail(std::string("declares ") + std::to_string(count) + " " + what +
           " but the file is too short for them (truncated or corrupt)");
    }
  }

  [[noreturn]] void Fail(const std::string& problem) const {
    throw base::FormatError(source_, problem, "byte " + std::to_string(offset_));
  }

 private:
  void Require(std::size_t n, const char* what) {
    if (n > remaining()) {
      Fail(std::string("file ends inside ") + what + " (truncated)");
    }
  }

  std::string_view bytes_;
  std::string source_;
  bool big_endian_;
  std::size_t offset_ = 0;
};

// Line-oriented text scanning with line numbers for messages.
class LineReader {
 public:
  LineReader(std::string_view text, std::string source) : text_(text), source_(std::move(source)) {}

  // Next line without its terminator ("\n", "\r\n"); false at the end.
  bool Next(std::string_view* line) {
    if (pos_ >= text_.size()) return false;
    std::size_t end = text_.find('\n', pos_);
    if (end == std::string_view::npos) end = text_.size();
    std::string_view l = text_.substr(pos_, end - pos_);
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    pos_ = end + 1;
    ++line_number_;
    *line = l;
    return true;
  }
  int line_number() const { return line_number_; }
  std::size_t position() const { return pos_ > text_.size() ? text_.size() : pos_; }
  [[noreturn]] void Fail(const std::string& problem) const {
    throw base::FormatError(source_, problem, "line " + std::to_string(line_number_));
  }
  const std::string& source() const { return source_; }

 private:
  std::string_view text_;
  std::string source_;
  std::size_t pos_ = 0;
  int line_number_ = 0;
};

// Splits on blanks (spaces, tabs).
std::vector<std::string_view> SplitWords(std::string_view line);

// Strict number parsing of a whole token; false when it is not a number.
bool ParseDouble(std::string_view token, double* value);
bool ParseInt64(std::string_view token, std::int64_t* value);

std::string_view Trim(std::string_view s);
std::string ToLower(std::string_view s);

// True when bytes look like text (no NUL and few control characters in the first 4 KiB).
bool LooksLikeText(std::string_view bytes);

// Inflates gzip (or zlib when `zlib_header`) data; throws FormatError when it is corrupt or
// would exceed max_output bytes.
std::string Inflate(std::string_view compressed, const std::string& source, bool zlib_header,
                    std::size_t max_output);

}  // namespace resectar::io::internal
