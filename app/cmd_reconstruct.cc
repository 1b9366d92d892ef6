// `resectar reconstruct --case DIR`: exploratory video -> keyframes -> COLMAP SfM -> dense cloud
// (or stereo pairs) -> keyframes/, sfm/, cloud/dense.ply (core paper §2.3).
#include "app/commands.h"

namespace resectar::app {

Command ReconstructCommand() {
  return CaseCommand<recon::ReconstructOptions>("reconstruct",
                                                "exploration video -> keyframes -> COLMAP SfM -> dense point cloud (or stereo)",
                                                "case folder", pipeline::RunReconstruct);
}

}  // namespace resectar::app
