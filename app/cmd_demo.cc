// `resectar demo [--case DIR] [--out DIR] [--force]`: the whole pipeline on a copy of a case (the
// bundled sample by default), never writing into the source or sample_cases/
// (core/pipeline/demo.cc).
#include <iostream>

#include "app/commands.h"

namespace resectar::app {

Command DemoCommand() {
  return OptionsCommand<pipeline::DemoOptions>(
      "demo", "run the pipeline on a copy of a case (the bundled sample by default)",
      [](const pipeline::DemoOptions& o, CommandContext& context) {
        const auto on_stage = [&context](const pipeline::StageResult& r) {
          context.console().Finish();
          std::cout << r.stage << ": " << ToString(r.status) << " in " << r.elapsed_s << " s — " << r.message
                    << std::endl;
        };
        return context.Finish(pipeline::RunDemo(o, context.progress(), context.cancel(), on_stage));
      });
}

}  // namespace resectar::app
