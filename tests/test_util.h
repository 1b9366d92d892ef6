// Helpers for tests: a fresh temporary folder per test, and the shared public data folder.
#pragma once

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

namespace resectar::test {

namespace fs = std::filesystem;

// A unique, empty folder removed at destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const fs::path& path() const { return path_; }
  fs::path operator/(const std::string& name) const { return path_ / name; }

 private:
  fs::path path_;
};

// ../shared/data/<name> when present; empty otherwise (the test should GTEST_SKIP()).
fs::path SharedData(const std::string& name);

void WriteBytes(const fs::path& path, const std::string& bytes);

}  // namespace resectar::test

#define RESECTAR_REQUIRE_SHARED(var, name)                                           \
  const auto var = ::resectar::test::SharedData(name);                              \
  if (var.empty()) GTEST_SKIP() << "shared test data '" << name << "' is not here"
