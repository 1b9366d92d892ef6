// `resectar info PATH [--json]`: describes a file or a case folder. Read-only: writes nothing,
// not even a log, so it is safe on any input.
#include <iostream>

#include "app/commands.h"
#include "core/io/describe.h"

namespace resectar::app {

Command InfoCommand() {
  Command c;
  c.name = "info";
  c.summary = "describe a mesh, label volume, point cloud, calibration, COLMAP model, video or case";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    struct State {
      std::string path;
      bool json = false;
    };
    auto state = std::make_shared<State>();
    set.Positional("path", state->path, "file or folder to describe");
    set.Flag("json", state->json, "print JSON instead of text");
    return [state](CommandContext&) {
      const io::Description d = io::Describe(state->path);
      if (state->json) {
        std::cout << d.ToJson().dump(2) << std::endl;
      } else {
        std::cout << d.ToText();
      }
      if (!d.ok()) {
        std::cerr << "resectar info: " << state->path << ": " << d.errors.size()
                  << (d.errors.size() == 1 ? " problem: " : " problems, first: ") << d.errors.front() << std::endl;
        return kExitFailed;
      }
      return kExitOk;
    };
  };
  return c;
}

}  // namespace resectar::app
