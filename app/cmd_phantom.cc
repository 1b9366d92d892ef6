// `resectar phantom --out DIR [--seed N] [--organ kidney|uterus|FILE] [options]`: a synthetic
// case with ground truth (videos, deformation, ports), for tests, benchmarks and rehearsals.
#include "app/commands.h"

namespace resectar::app {

Command PhantomCommand() {
  Command c;
  c.name = "phantom";
  c.summary = "generate a synthetic case with ground truth (organ, tumours, videos, ports)";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    struct State {
      std::string out;
      phantom::PhantomOptions options;
    };
    auto state = std::make_shared<State>();
    set.Path("out", state->out, "new or empty folder for the case", true);
    state->options.Declare(set);
    return [state](CommandContext& context) {
      return context.Finish(pipeline::RunPhantom(state->out, state->options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
