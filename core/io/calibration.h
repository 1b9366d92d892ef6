// Camera calibration in OpenCV FileStorage (YAML or XML), DESIGN.md §3:
//   image_width, image_height, camera_matrix (3×3), distortion_coefficients (1×N, N in
//   {4, 5, 8, 12, 14}); a stereo calibration adds camera_matrix_right,
//   distortion_coefficients_right, R and T (right camera from left: x_r = R·x_l + T, T in mm).
// Pixel convention: OpenCV's, the centre of the top-left pixel is (0, 0).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/rasterizer.h"

namespace resectar::io {

struct CameraIntrinsics {
  int width = 0;   // [px]
  int height = 0;  // [px]
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // fx, fy, cx, cy [px]
  Eigen::VectorXd distortion;                       // OpenCV order k1 k2 p1 p2 [k3 ...]

  double fx() const { return K(0, 0); }
  double fy() const { return K(1, 1); }
  double cx() const { return K(0, 2); }
  double cy() const { return K(1, 2); }
  // Horizontal and vertical field of view [rad] of the pinhole model.
  double HorizontalFov() const;
  double VerticalFov() const;
};

struct StereoExtrinsics {
  Eigen::Matrix3d right_from_left_R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d right_from_left_t = Eigen::Vector3d::Zero();  // [mm]
  double baseline_mm() const { return right_from_left_t.norm(); }
};

struct Calibration {
  CameraIntrinsics left;
  std::optional<CameraIntrinsics> right;
  std::optional<StereoExtrinsics> stereo;
  bool is_stereo() const { return right.has_value() && stereo.has_value(); }
};

// The undistorted pinhole of a calibrated camera, for the rasterizer (distortion is applied to
// rendered images separately, geometry::LensDistortion).
geometry::PinholeCamera ToPinhole(const CameraIntrinsics& camera);

// The camera matrix (3×3) and distortion row (1×N) as OpenCV's functions take them.
cv::Mat CameraMatrix(const CameraIntrinsics& camera);
cv::Mat DistortionRow(const CameraIntrinsics& camera);
// The pose OpenCV's PnP returns (Rodrigues rvec, tvec; CV_64F 3×1) as camera_from_object.
Eigen::Isometry3d PoseFromRodrigues(const cv::Mat& rvec, const cv::Mat& tvec);

// Reads .yml/.yaml/.xml; throws IoError / FormatError naming the file and the field.
Calibration ReadCalibration(const std::filesystem::path& path);

// Writes atomically in the same layout (format by extension). `notes` are written as extra
// string fields after the contract's (how the calibration was made: `calibration_source`,
// `calibration_rms_px` …); readers ignore them. Keys must be FileStorage identifiers.
void WriteCalibration(const std::filesystem::path& path, const Calibration& calibration,
                      const std::vector<std::pair<std::string, std::string>>& notes = {});

}  // namespace resectar::io
