// `calibrate` (issue 18): a camera.yml from pattern views, or from another calibration layout.
//
//   resectar calibrate --images DIR | --video FILE --pattern SPEC [--stereo] --out camera.yml
//   resectar calibrate --import FILE|DIR [--image-size WxH] [--images DIR --pattern SPEC] --out camera.yml
//
// Pattern views (calib/pattern.h for SPEC): images in DIR in natural name order (files that are
// not images skipped), or for --stereo DIR/left/ and DIR/right/ paired by the number in their
// names; from a video, well-spread sharp views picked automatically (coverage and pose
// diversity, blurred frames rejected) — with --stereo a side-by-side video, both eyes in each
// frame, a view kept only when both halves show the pattern. Mono: calibrateCamera; stereo: each eye, then
// stereoCalibrate refining both eyes with R, T (--fix-intrinsics keeps each eye's own: on
// rendered truth that turned a 0.1 % focal error into 0.57 mm of t_z). Views
// whose RMS exceeds --outlier-factor × the median are dropped one at a time.
//
// Beside --out it writes reports/calibrate.json (RMS, per-view errors and the dropped views,
// the parameters' standard deviations, for stereo the baseline, its jackknife spread and the
// epipolar error; for --import what was read and the direction check), calibration_views.csv,
// calibration_coverage.png and calibration_errors.png. Nothing is written when it fails, and
// an existing --out is kept unless --force.
#pragma once

#include <string>

#include "core/base/option_set.h"
#include "core/pipeline/stage.h"

namespace resectar::pipeline {

struct CalibrateOptions {
  std::string images;           // folder of pattern views
  std::string video;            // or a video of the pattern
  std::string pattern;          // chessboard:… | charuco:… | dots:…
  bool stereo = false;
  std::string import_from;      // --import: a calibration file or folder in another layout
  std::string image_size;       // "WxH" for --import layouts that store none
  std::string out;              // camera.yml (.yml/.yaml/.xml)
  std::string distortion = "k5";  // k4 | k5 | rational | thin-prism
  int max_views = 30;           // video: views kept
  double outlier_factor = 3.0;  // a view is dropped above this × the median RMS
  bool fix_intrinsics = false;  // stereo: keep each eye's own calibration, solve R, T only
  bool force = false;           // replace an existing --out
  void Declare(base::OptionSet& set);
  bool Check() const;
};

StageResult RunCalibrate(const CalibrateOptions& options, const base::ProgressCallback& progress = {},
                         const base::CancellationToken& cancel = {});

// `handeye` (issue 18, seed 002 §3.2; calib/handeye.h for the frames):
//   resectar handeye --images DIR --poses DIR --pattern SPEC --calibration camera.yml [--stereo] --out handeye.json
// DIR holds the pattern views (as calibrate reads them); --poses DIR the tracker's 4×4 text
// poses, tracker_from_marker (the marker's coordinates to the tracker's, mm), one per capture,
// paired with the views by the last number in their names; files whose names say "model" or
// "board" are the board's own marker (the board moved). Every view needs a pose (a view
// without one is refused by name); poses without a view are listed and ignored. handeye.json:
// every OpenCV method (left eye), the stacked stereo Tsai, the refinement (the answer:
// hand_from_camera for the left eye, and the right eye's through the stereo calibration), the
// reprojection RMS and the spread of the board's implied pose per solution, leave-one-out
// residuals, the left/right closure, and each transform's convention.
struct HandEyeOptions {
  std::string images;
  std::string poses;
  std::string pattern;
  std::string calibration;
  bool stereo = false;
  bool poses_inverted = false;  // the files hold marker_from_tracker instead
  std::string out;
  bool force = false;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

StageResult RunHandEye(const HandEyeOptions& options, const base::ProgressCallback& progress = {},
                       const base::CancellationToken& cancel = {});

}  // namespace resectar::pipeline
