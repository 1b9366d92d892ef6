// `resectar demo [--case DIR] [--out DIR] [--force]`: the whole pipeline on a copy of a case (the
// bundled sample by default), never writing into the source or sample_cases/
// (core/pipeline/demo.cc).
#include <iostream>

#include "app/commands.h"

namespace resectar::app {

Command DemoCommand() {
  Command c;
  c.name = "demo";
  c.summary = "run the pipeline on a copy of a case (the bundled sample by default)";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<pipeline::DemoOptions>();
    options->Declare(set);
    return [options](CommandContext& context) {
      const auto on_stage = [&context](const pipeline::StageResult& r) {
        context.console().Finish();
        std::cout << r.stage << ": " << ToString(r.status) << " in " << r.elapsed_s << " s — " << r.message << std::endl;
      };
      return context.Finish(pipeline::RunDemo(*options, context.progress(), context.cancel(), on_stage));
    };
  };
  return c;
}

}  // namespace resectar::app
