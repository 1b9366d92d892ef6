#include "core/base/file_util.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <random>

#include "core/base/error.h"

namespace resectar::base {

std::string ReadFileBytes(const fs::path& path, std::uint64_t max_bytes) {
  std::error_code ec;
  const auto status = fs::status(path, ec);
  if (ec || !fs::exists(status)) throw IoError(path.string(), "file not found");
  if (fs::is_directory(status)) throw IoError(path.string(), "is a folder, expected a file");
  const std::uint64_t size = fs::file_size(path, ec);
  if (ec) throw IoError(path.string(), "cannot determine file size: " + ec.message());
  if (size > max_bytes) {
    throw IoError(path.string(), "file is too large (" + std::to_string(size) + " bytes)");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string(), std::string("cannot open: ") + std::strerror(errno));
  std::string bytes(size, '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(size));
  if (static_cast<std::uint64_t>(in.gcount()) != size) {
    throw IoError(path.string(), "read failed after " + std::to_string(in.gcount()) + " bytes");
  }
  return bytes;
}

namespace {
fs::path MakeTempName(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  std::random_device rd;
  const std::string suffix = ".tmp." + std::to_string(::getpid()) + "." +
                             std::to_string(counter++) + "." + std::to_string(rd() % 100000);
  return path.parent_path() / ("." + path.filename().string() + suffix);
}
}  // namespace

AtomicFile::AtomicFile(const fs::path& path) : path_(path) {
  std::error_code ec;
  if (!path_.parent_path().empty()) {
    fs::create_directories(path_.parent_path(), ec);
    if (ec) throw IoError(path_.parent_path().string(), "cannot create folder: " + ec.message());
  }
  if (fs::is_directory(path_, ec)) throw IoError(path_.string(), "is a folder, cannot write it");
  temp_path_ = MakeTempName(path_);
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    std::error_code ec;
    fs::remove(temp_path_, ec);
  }
}

void AtomicFile::Commit() {
  const int fd = ::open(temp_path_.c_str(), O_RDONLY);
  if (fd < 0) throw IoError(path_.string(), "temporary file was not written");
  ::fsync(fd);
  ::close(fd);
  if (std::rename(temp_path_.c_str(), path_.c_str()) != 0) {
    throw IoError(path_.string(), std::string("cannot replace: ") + std::strerror(errno));
  }
  committed_ = true;
}

void WriteFileAtomic(const fs::path& path, const std::string& bytes) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
    if (!out) throw IoError(path.string(), std::string("cannot write: ") + std::strerror(errno));
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) throw IoError(path.string(), "write failed (disk full?)");
  }
  file.Commit();
}

std::string LowerExtension(const fs::path& path) {
  std::string name = path.filename().string();
  std::transform(name.begin(), name.end(), name.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  const auto dot = name.rfind('.');
  if (dot == std::string::npos || dot == 0) return "";
  std::string ext = name.substr(dot + 1);
  if (ext == "gz") {
    const auto dot2 = name.rfind('.', dot - 1);
    if (dot2 != std::string::npos && dot2 != 0) ext = name.substr(dot2 + 1);
  }
  return ext;
}

bool IsInside(const fs::path& path, const fs::path& folder) {
  std::error_code ec;
  const fs::path p = fs::weakly_canonical(fs::absolute(path), ec).lexically_normal();
  const fs::path f = fs::weakly_canonical(fs::absolute(folder), ec).lexically_normal();
  auto pi = p.begin();
  for (auto fi = f.begin(); fi != f.end(); ++fi, ++pi) {
    if (fi->empty()) continue;  // trailing separator
    if (pi == p.end() || *pi != *fi) return false;
  }
  return true;
}

}  // namespace resectar::base
