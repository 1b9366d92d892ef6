// `resectar prepare --case DIR`: segmentation (surfaces or a label volume) -> repaired surfaces,
// safe margins, tetrahedral StVK model -> CASE/model/ (core paper §2.1).
#include "app/commands.h"

namespace resectar::app {

Command PrepareCommand() {
  return CaseCommand<prep::PrepareOptions>("prepare",
                                           "segmentation -> repaired surfaces, safe margins and a tetrahedral StVK model",
                                           "case folder", pipeline::RunPrepare);
}

}  // namespace resectar::app
