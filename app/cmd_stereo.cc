// `resectar stereo`: depth and a point cloud of one calibrated stereo pair
// (core/pipeline/stereo_stage.h).
#include "app/commands.h"
#include "core/pipeline/stereo_stage.h"

namespace resectar::app {

Command StereoCommand() {
  return OptionsCommand<pipeline::StereoOptions>(
      "stereo", "depth and a point cloud of one calibrated stereo pair (census or SGBM, superpixel refinement)",
      [](const pipeline::StereoOptions& options, CommandContext& context) {
        return context.Finish(pipeline::RunStereo(options, context.progress(), context.cancel()));
      });
}

}  // namespace resectar::app
