// `resectar new-case --out DIR --organ FILE [--tumour FILE ...] | --label-volume FILE --labels
// organ=1,tumour=2 ... --calibration FILE --exploration VIDEO --live VIDEO|--camera N
// [--ports FILE] [--space RAS|LPS] [--link]`: a case from the user's own files (new_case.h).
#include "app/commands.h"
#include "core/pipeline/new_case.h"

namespace resectar::app {

Command NewCaseCommand() {
  Command c;
  c.name = "new-case";
  c.summary = "make a case folder from your own files (segmentation, calibration, videos, ports), checked first";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<pipeline::NewCaseOptions>();
    options->Declare(set);
    return [options](CommandContext& context) {
      return context.Finish(pipeline::RunNewCase(*options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
