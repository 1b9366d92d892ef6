#include "core/io/parse_util.h"

#include <zlib.h>

#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdlib>

namespace resectar::io::internal {

std::vector<std::string_view> SplitWords(std::string_view line) {
  std::vector<std::string_view> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    std::size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
    if (j > i) words.push_back(line.substr(i, j - i));
    i = j;
  }
  return words;
}

bool ParseDouble(std::string_view token, double* value) {
  if (token.empty() || token.size() > 64) return false;
  // strtod handles "1e5", "nan", "inf"; std::from_chars for double is missing in GCC 12's
  // libstdc++ for some inputs, so copy to a terminated buffer.
  char buffer[65];
  std::memcpy(buffer, token.data(), token.size());
  buffer[token.size()] = '\0';
  char* end = nullptr;
  *value = std::strtod(buffer, &end);
  return end == buffer + token.size();
}

bool ParseInt64(std::string_view token, std::int64_t* value) {
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  const auto [ptr, ec] = std::from_chars(token.data(), token.data() + token.size(), *value);
  return ec == std::errc() && ptr == token.data() + token.size() && !token.empty();
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

std::string ToLower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

bool LooksLikeText(std::string_view bytes) {
  const std::size_t n = std::min<std::size_t>(bytes.size(), 4096);
  std::size_t control = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(bytes[i]);
    if (c == 0) return false;
    if (c < 32 && c != '\n' && c != '\r' && c != '\t') ++control;
  }
  return control * 20 <= n;
}

std::string Inflate(std::string_view compressed, const std::string& source, bool zlib_header,
                    std::size_t max_output) {
  z_stream zs{};
  if (inflateInit2(&zs, zlib_header ? MAX_WBITS : 16 + MAX_WBITS) != Z_OK) {
    throw base::FormatError(source, "cannot initialise decompression");
  }
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(compressed.data()));
  zs.avail_in = static_cast<uInt>(compressed.size());
  std::string out;
  char buffer[1 << 16];
  int ret = Z_OK;
  while (ret != Z_STREAM_END) {
    zs.next_out = reinterpret_cast<Bytef*>(buffer);
    zs.avail_out = sizeof(buffer);
    ret = inflate(&zs, Z_NO_FLUSH);
    if (ret != Z_OK && ret != Z_STREAM_END) {
      inflateEnd(&zs);
      throw base::FormatError(source, std::string("compressed data is corrupt or truncated (") +
                                          (zs.msg ? zs.msg : "zlib error") + ")");
    }
    const std::size_t produced = sizeof(buffer) - zs.avail_out;
    if (produced == 0 && zs.avail_in == 0 && ret != Z_STREAM_END) {
      inflateEnd(&zs);
      throw base::FormatError(source, "compressed data is truncated");
    }
    out.append(buffer, produced);
    if (out.size() > max_output) {
      inflateEnd(&zs);
      throw base::FormatError(source, "decompressed data is larger than its header declares");
    }
  }
  inflateEnd(&zs);
  return out;
}

}  // namespace resectar::io::internal
