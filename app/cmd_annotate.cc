// `resectar annotate --case DIR [--contours F] [--init F] [--crop F] | --simulate [--seed N]`:
// the operator's input for the keyframes, imported and validated, or simulated on a phantom
// (core/pipeline/annotate.cc).
#include "app/commands.h"

namespace resectar::app {

Command AnnotateCommand() {
  return CaseCommand<pipeline::AnnotateOptions>(
      "annotate", "import (and validate) the operator's keyframe annotations, or --simulate them on a phantom",
      "case folder", pipeline::RunAnnotate);
}

}  // namespace resectar::app
