// Synthetic views of a calibration pattern through a known camera, for tests and the phantom's
// calibration captures (issue 18 item 7): every image pixel is undistorted with the camera's
// own distortion model, its ray met with the board plane, and the printed pattern
// (DrawPattern) sampled there, so the truth is exactly the calibration's model.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

#include "core/calib/pattern.h"
#include "core/io/calibration.h"

namespace resectar::calib {

struct RenderSettings {
  double px_per_mm = 20.0;     // resolution of the printed pattern that is sampled
  double blur_sigma_px = 0.6;  // optics, after sampling [px]
  double noise_sigma = 2.0;    // grey levels (0–255)
  std::uint32_t seed = 1;
  int background = 70;         // grey level off the printed sheet
};

// A BGR image of `pattern` seen by `camera` with the board at camera_from_board (the board
// frame of pattern.h, mm; x_cam = R·x_board + t). `printed` may hold DrawPattern(pattern,
// settings.px_per_mm) to save redrawing it per view.
cv::Mat RenderPatternView(const Pattern& pattern, const io::CameraIntrinsics& camera, const cv::Matx33d& R,
                          const cv::Vec3d& t, const RenderSettings& settings, const cv::Mat& printed = {});

// The true pixel positions of every pattern point in that view (OpenCV's projectPoints).
std::vector<cv::Point2f> ProjectPattern(const Pattern& pattern, const io::CameraIntrinsics& camera, const cv::Matx33d& R,
                                        const cv::Vec3d& t);

}  // namespace resectar::calib
