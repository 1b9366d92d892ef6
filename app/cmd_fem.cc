// `resectar fem --rest REST.vtu --deformed DEF.vtu [--young E] [--poisson NU] [--out OUT.vtu]
// [--report FILE.json]`: the StVK energy of a deformed state, internal forces, element quality
// and inverted tets (core/pipeline/fem_inspect.cc).
#include "app/commands.h"

namespace resectar::app {

Command FemCommand() {
  Command c;
  c.name = "fem";
  c.summary = "StVK energy, internal forces and element quality of a deformed tet mesh";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<pipeline::FemOptions>();
    options->Declare(set);
    return [options](CommandContext& context) {
      return context.Finish(pipeline::RunFem(*options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
