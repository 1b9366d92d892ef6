// Mono and stereo camera calibration from pattern detections (issue 18; Zhang's method as seed
// 002 §4.1 uses it: OpenCV's calibrateCamera and stereoCalibrate), with the views that do not
// fit dropped as outliers, parameter standard deviations, per-view errors, the stereo epipolar
// error, and the report's pictures (coverage map, per-view error plot).
//
// Frames: a view's pose is board → camera (x_cam = R·x_board + t, mm); the stereo extrinsics are
// right camera from left (io::StereoExtrinsics, DESIGN.md §3's camera.yml).
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/calib/pattern.h"
#include "core/io/calibration.h"

namespace resectar::calib {

// OpenCV's distortion models: k4 = k1 k2 p1 p2; k5 adds k3; rational = 8 (k4–k6);
// thin-prism = 12 (rational + s1–s4).
enum class DistortionModel { kK4, kK5, kRational, kThinPrism };
// "k4", "k5", "rational", "thin-prism"; throws base::InputError otherwise.
DistortionModel ParseDistortionModel(const std::string& name);
const char* ToString(DistortionModel m);

struct CalibrationSettings {
  DistortionModel model = DistortionModel::kK5;
  double outlier_factor = 3.0;   // a view is dropped when its RMS exceeds this × the median RMS …
  double outlier_min_px = 0.5;   // … and this [px]
  int min_views = 3;             // fewer usable views than this is an error
  bool fix_intrinsics = false;   // stereo: true = each eye's own calibration kept, only R, T solved;
                                 // false = both eyes refined with R, T from those
  bool fix_principal_point = false;
  bool fix_aspect_ratio = false;
};

// One eye's result. Per-view arrays are over `views` (indices into the detections given).
struct EyeCalibration {
  io::CameraIntrinsics camera;
  double rms_px = 0.0;
  std::vector<int> views;
  std::vector<double> view_rms_px;
  std::vector<std::pair<int, double>> dropped;  // (view index, its RMS when dropped [px])
  // OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 τx τy; only the model's.
  std::vector<double> std_dev;
  std::vector<cv::Vec3d> rvecs, tvecs;  // board → camera per used view (Rodrigues, mm)
};

// Calibrates one camera. Views with fewer than pattern.min_points() points are skipped (as
// dropped with RMS −1). Throws base::InputError when fewer than settings.min_views are usable.
EyeCalibration CalibrateEye(const Pattern& pattern, const std::vector<Detection>& views, cv::Size image_size,
                            const CalibrationSettings& settings);

struct StereoCalibration {
  EyeCalibration left, right;
  io::StereoExtrinsics extrinsics;
  double rms_px = 0.0;                 // stereoCalibrate's, over both eyes
  std::vector<int> pairs;              // pair indices used
  std::vector<double> pair_rms_px;     // per used pair (both eyes)
  std::vector<std::pair<int, double>> dropped;
  double epipolar_rms_px = 0.0;        // distance of each right point to its left point's
  double epipolar_max_px = 0.0;        // epipolar line, on undistorted pixels
  bool intrinsics_fixed = true;
  double baseline_jackknife_std_mm = 0.0;  // leave-one-pair-out spread of the baseline
};

// Calibrates a stereo pair: each eye alone (CalibrateEye on the pairs both eyes saw), then
// stereoCalibrate on the points both eyes saw in each pair.
StereoCalibration CalibrateStereo(const Pattern& pattern, const std::vector<Detection>& left,
                                  const std::vector<Detection>& right, cv::Size image_size,
                                  const CalibrationSettings& settings);

// The points both detections share, as (object, left pixel, right pixel).
void CommonPoints(const Pattern& pattern, const Detection& a, const Detection& b, std::vector<cv::Point3f>* object,
                  std::vector<cv::Point2f>* pa, std::vector<cv::Point2f>* pb);

// Where the image was covered: each used view's point hull in its own colour over a 6×8 grid of
// the image, the fraction of cells touched written on it. `covered_fraction` gets that fraction.
cv::Mat CoverageMap(const std::vector<Detection>& views, const std::vector<int>& used,
                    cv::Size image_size, double* covered_fraction);
// A bar per view (RMS [px]), dropped views in red, the median as a line.
cv::Mat ViewErrorPlot(const std::vector<std::string>& names, const std::vector<double>& rms_px,
                      const std::vector<bool>& dropped);

}  // namespace resectar::calib
