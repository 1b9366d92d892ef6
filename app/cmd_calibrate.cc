// `resectar calibrate`: camera / stereo calibration from pattern views or a video, or --import
// of another layout (core/pipeline/calibrate_stage.h).
#include "app/commands.h"
#include "core/pipeline/calibrate_stage.h"

namespace resectar::app {

Command CalibrateCommand() {
  return OptionsCommand<pipeline::CalibrateOptions>(
      "calibrate", "camera / stereo calibration from pattern images or video, or --import of other layouts",
      [](const pipeline::CalibrateOptions& options, CommandContext& context) {
        return context.Finish(pipeline::RunCalibrate(options, context.progress(), context.cancel()));
      });
}

}  // namespace resectar::app

namespace resectar::app {

Command HandEyeCommand() {
  return OptionsCommand<pipeline::HandEyeOptions>(
      "handeye", "hand-eye calibration (AX = XB, binocular refinement) from pattern views + tracker poses",
      [](const pipeline::HandEyeOptions& options, CommandContext& context) {
        return context.Finish(pipeline::RunHandEye(options, context.progress(), context.cancel()));
      });
}

}  // namespace resectar::app
