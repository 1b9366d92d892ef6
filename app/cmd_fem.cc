// `resectar fem --rest REST.vtu --deformed DEF.vtu [--young E] [--poisson NU] [--out OUT.vtu]
// [--report FILE.json]`: the StVK energy of a deformed state, internal forces, element quality
// and inverted tets (core/pipeline/fem_inspect.cc).
#include "app/commands.h"

namespace resectar::app {

Command FemCommand() {
  return OptionsCommand<pipeline::FemOptions>(
      "fem", "StVK energy, internal forces and element quality of a deformed tet mesh",
      [](const pipeline::FemOptions& o, CommandContext& context) {
        return context.Finish(pipeline::RunFem(o, context.progress(), context.cancel()));
      });
}

}  // namespace resectar::app
