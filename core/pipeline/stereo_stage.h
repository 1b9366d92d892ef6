// `stereo` (issue 19 item 1): depth of one calibrated stereo pair (recon/stereo_depth.h).
//
//   resectar stereo --left IMG --right IMG --calibration camera.yml --out cloud.ply
//                   [--mask PNG] [--matcher census|sgbm] [--no-refine] [--height H] [--z-range MIN,MAX]
//
// The mask is in the left image's raw pixels, non-zero meaning "reconstruct here". Writes the
// binary PLY (points in the UNRECTIFIED left camera frame of camera.yml, mm, with colours),
// depth.tiff beside it (32-bit float left-camera z per raw left pixel, mm, 0 where none),
// depth.png (the same, colour-mapped, for a person) and reports/stereo.json (valid fraction in
// the mask before and after refinement, the disparity range, the highlights masked, the time
// per part). Existing outputs are kept unless --force; nothing is written when it fails.
#pragma once

#include <string>

#include "core/base/option_set.h"
#include "core/pipeline/stage.h"
#include "core/recon/stereo_depth.h"

namespace resectar::pipeline {

struct StereoOptions {
  std::string left, right, calibration, out, mask;
  recon::StereoMatcher matcher = recon::StereoMatcher::kCensus;
  bool refine = true;
  int height = 288;             // matching height (seed 000 §2.3; 0: the raw height)
  std::string z_range = "15,250";  // mm
  bool force = false;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

StageResult RunStereo(const StereoOptions& options, const base::ProgressCallback& progress = {},
                      const base::CancellationToken& cancel = {});

}  // namespace resectar::pipeline
