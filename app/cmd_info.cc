// `resectar info PATH [--json]`: describes a file or a case folder. Read-only: writes nothing,
// not even a log, so it is safe on any input.
#include <iostream>

#include "app/commands.h"
#include "core/io/describe.h"

namespace resectar::app {

namespace {
struct InfoOptions {
  std::string path;   // file or folder to describe
  bool json = false;  // print JSON instead of text
  bool Check() const { return !path.empty(); }
};

int RunInfo(const InfoOptions& options, CommandContext& /*context*/) {
  const io::Description d = io::Describe(options.path);
  if (options.json) {
    std::cout << d.ToJson().dump(2) << std::endl;
  } else {
    std::cout << d.ToText();
  }
  if (!d.ok()) {
    std::cerr << "resectar info: " << options.path << ": " << d.errors.size()
              << (d.errors.size() == 1 ? " problem: " : " problems, first: ") << d.errors.front()
              << std::endl;
    return kExitFailed;
  }
  return kExitOk;
}
}  // namespace

Command InfoCommand() {
  Command c;
  c.name = "info";
  c.summary = "describe a mesh, label volume, point cloud, calibration, COLMAP model, video or case";
  c.setup = [](CLI::App* sub) {
    auto options = std::make_shared<InfoOptions>();
    sub->add_option("path", options->path, "file or folder to describe")->required();
    sub->add_flag("--json", options->json, "print JSON instead of text");
    return [options](CommandContext& context) { return RunInfo(*options, context); };
  };
  return c;
}

}  // namespace resectar::app
