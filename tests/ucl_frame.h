// Frame 1095 of the shared UCL stereo laparoscope set (../shared/data/ucl-stereo-lap-calib): the
// undistorted board pair, its imported calibration and the 140 board corners detected in each
// eye (14 × 10 inner corners, row-major) — the real-data reference of the stereo tests.
#pragma once

#include <filesystem>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/io/calibration.h"

namespace resectar::test {

struct UclFrame1095 {
  io::Calibration calibration;
  cv::Mat left, right;                         // BGR, 1920×1080
  std::vector<Eigen::Vector2d> left_corners, right_corners;
};

// `dir` is the set's folder (SharedData("ucl-stereo-lap-calib")). Empty images or corner lists
// when a file is missing (the caller asserts).
UclFrame1095 LoadUclFrame1095(const std::filesystem::path& dir);

}  // namespace resectar::test
