#include "tests/test_util.h"

#include <unistd.h>

#include <atomic>
#include <fstream>

namespace resectar::test {

TempDir::TempDir() {
  static std::atomic<int> counter{0};
  path_ = fs::temp_directory_path() /
          ("resectar-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  fs::remove_all(path_);
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

fs::path SharedData(const std::string& name) {
  const fs::path p = fs::path(RESECTAR_SHARED_DATA_DIR) / name;
  std::error_code ec;
  return fs::exists(p, ec) ? p : fs::path();
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace resectar::test
