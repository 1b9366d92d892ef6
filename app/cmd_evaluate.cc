// `resectar evaluate --case DIR`: compares the case's results with its ground truth and writes
// reports/evaluate.json.
#include "app/commands.h"

namespace resectar::app {

Command EvaluateCommand() {
  return CaseCommand<eval::EvaluateOptions>("evaluate", "compare a case's results with its ground truth (phantoms)",
                                            "case folder with ground_truth/", pipeline::RunEvaluate);
}

}  // namespace resectar::app
