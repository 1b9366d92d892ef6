// `resectar ports --case DIR --measured NAME=X,Y,Z;... [--frame N] | --shafts FILE [--frame N]
// [--force]`: the case's incision ports, entered or estimated from tool shafts (ports_stage.h).
#include "app/commands.h"
#include "core/pipeline/ports_stage.h"

namespace resectar::app {

Command PortsCommand() {
  Command c;
  c.name = "ports";
  c.summary = "define the incision ports: measured positions, or where tool shafts marked in keyframes converge";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    struct State {
      std::string case_dir;
      pipeline::PortsOptions options;
    };
    auto state = std::make_shared<State>();
    set.Path("case", state->case_dir, "case folder", true);
    state->options.Declare(set);
    return [state](CommandContext& context) {
      return context.Finish(pipeline::RunPorts(state->case_dir, state->options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
