#include "core/base/resources.h"

#include "core/base/error.h"

#ifndef RESECTAR_RESOURCES_DIR
#define RESECTAR_RESOURCES_DIR ""
#endif

namespace resectar::base {

namespace fs = std::filesystem;

fs::path FindResource(const std::string& name) {
  const fs::path compiled = fs::path(RESECTAR_RESOURCES_DIR) / name;
  std::error_code ec;
  if (fs::exists(compiled, ec)) return compiled;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  for (fs::path dir = exe.parent_path(); !dir.empty() && dir != dir.root_path(); dir = dir.parent_path()) {
    if (fs::exists(dir / "resources" / name, ec)) return dir / "resources" / name;
  }
  throw IoError(compiled.string(), "is not found (nor in a resources/ folder above " + exe.parent_path().string() + ")");
}

}  // namespace resectar::base
