// The stereo phantom the live-video tests and benchmarks of the stereo seeds run on (roi-track,
// safety-volume): the analytic deformation (seconds, no CalculiX), a short exploration and 8 s of
// live video — the camera moving over the organ, the 3D instruments, the organ out of view, the
// lens-cleaning blackout.
#pragma once

#include "core/phantom/phantom.h"

namespace resectar::test {

inline phantom::PhantomOptions LiveStereoPhantom(int width = 640, int height = 360) {
  phantom::PhantomOptions o;
  o.deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
  o.stereo = true;
  o.width = width;
  o.height = height;
  o.exploration_s = 2.0;
  o.live_s = 8.0;
  return o;
}

}  // namespace resectar::test
