// Import of calibrations in the layouts people have (issue 18) into the project's camera.yml
// (io::Calibration, DESIGN.md §3):
//   - OpenCV FileStorage (.yml/.yaml/.xml): the project's own fields, OpenCV's calibration
//     sample's (camera_matrix, distortion_coefficients, image_width/height) and its stereo
//     sample's (M1, D1, M2, D2, R, T);
//   - the SciKit-Surgery layouts, by file name in one folder:
//       *left.intrinsic(s).txt / .xml   3×3 K           *left.distortion.txt / .xml   1×N
//       *right.…                         the same for the right eye
//       *l2r.txt    left → right (x_r = R·x_l + t): 3×3 R then t (12 numbers) or a 4×4 matrix
//       *l2r.4x4    the same as a 4×4 matrix
//       *r2l.txt    right → left (x_l = R·x_r + t), 4×4 (or 3×3 R then t); inverted here
//       *r2l.rotation.xml + *r2l.translation.xml   right → left as OpenCV matrices
//     These files carry no image size: it comes from the caller, or from an image in the folder.
//   - the interlaced stereo set: the same XML files, with fy ≈ fx / 2 because each eye is one
//     half-height field; kept as is (the K is right for the field images) and reported.
// The direction a file name claims is checked by CheckStereoDirection on detected corners.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/calib/image_set.h"
#include "core/calib/pattern.h"
#include "core/io/calibration.h"

namespace resectar::calib {

struct DirectionCheck {
  bool done = false;
  int pairs = 0;                 // stereo pairs the check used
  int points = 0;
  double rms_as_read_px = 0.0;   // right-eye reprojection of the left eye's PnP pose through R, T
  double rms_inverted_px = 0.0;  // … through the inverse transform
  bool inverted = false;         // the inverse fitted better and was kept
  std::string message;
};

struct ImportedCalibration {
  io::Calibration calibration;
  std::string layout;              // "opencv", "opencv-stereo-sample", "scikit-surgery"
  std::vector<std::string> files;  // what was read
  std::vector<std::string> notes;  // conventions found (interlaced, directions, image size)
  bool interlaced = false;
  DirectionCheck check;
};

// A rigid transform from a text (or OpenCV XML/YML) matrix file: 16 numbers (4×4, last row
// 0 0 0 1) or, when allowed, 12 (3×3 R then t); returned with the nearest rotation. Throws
// base::FormatError naming the file.
struct TransformChecks {
  bool allow_rotation_then_translation = true;
  double orthonormal_tolerance = 1e-4;  // |RRᵀ − I|
  double last_row_tolerance = 1e-9;
};
Eigen::Isometry3d ReadTransformFile(const fs::path& path, const TransformChecks& checks = {});

// `inputs`: one folder, or files. `image_size` is used where the layout has none (width 0:
// take it from the first image in the folder whose name says "left", else the first image).
// Throws base::IoError / FormatError / InputError naming the file and the problem.
ImportedCalibration ImportCalibration(const std::vector<fs::path>& inputs, cv::Size image_size = {});

// Detects `pattern` in up to `max_pairs` stereo pairs, poses the board by PnP in the left eye,
// and reprojects it into the right eye through the stereo transform as read and through its
// inverse; keeps (and may invert to) the better one when it is clearly better (half the RMS).
// Leaves `calibration` alone and says so when no pair shows the pattern in both eyes.
DirectionCheck CheckStereoDirection(const Pattern& pattern, const std::vector<StereoPair>& pairs,
                                    io::Calibration* calibration, int max_pairs = 6);

}  // namespace resectar::calib
