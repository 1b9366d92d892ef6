// File helpers shared by every reader and writer. Writes are atomic (DESIGN.md §2): the data
// goes to a temporary file in the target folder, is flushed to disk, and replaces the target
// with rename(), so a crash or a full disk never leaves a half-written result and an existing
// file is only replaced by a complete one.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace resectar::base {

namespace fs = std::filesystem;

// Reads a whole file. Throws IoError naming the path when it is missing, a folder, unreadable,
// or larger than max_bytes (a guard against reading a huge wrong file into memory).
std::string ReadFileBytes(const fs::path& path, std::uint64_t max_bytes = 4ull << 30);

// Writes `bytes` to `path` atomically; creates missing parent folders. Throws IoError.
void WriteFileAtomic(const fs::path& path, const std::string& bytes);

// Writes through a temporary file that becomes `path` only on Commit(). If the object is
// destroyed without Commit() (an exception while writing), the temporary is removed and the
// original file, if any, is untouched. temp_path() is the file to write (e.g. to hand to a
// library that writes by file name).
class AtomicFile {
 public:
  explicit AtomicFile(const fs::path& path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  const fs::path& temp_path() const { return temp_path_; }
  const fs::path& path() const { return path_; }
  // fsyncs the temporary and renames it onto path(). Throws IoError.
  void Commit();

 private:
  fs::path path_;
  fs::path temp_path_;
  bool committed_ = false;
};

// Lower-case extension without the dot; ".nii.gz" style double extensions are kept whole
// for "gz" files ("nii.gz").
std::string LowerExtension(const fs::path& path);

// True when `path` (after lexical normalisation) lies inside `folder`.
bool IsInside(const fs::path& path, const fs::path& folder);

}  // namespace resectar::base
