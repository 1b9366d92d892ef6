// Hand-eye calibration of a tracked (stereo) laparoscope (issue 18; seed 002 §3.2): the pose of
// the camera in the frame of the marker ("hand") the tracker follows, from captures of a
// calibration board, AX = XB.
//
// Frames and conventions (b_from_a maps points in frame a to frame b, mm):
//   tracker_from_hand[i]   the tracker's report of the laparoscope's marker for capture i
//   tracker_from_board_marker[i]  the board's own marker, when the board moves (optional)
//   camera_from_board[i]   the board's pose in the left (right) camera, by PnP
//   X = hand_from_camera   the unknown, for the left eye (the right eye's is
//                          X · left_from_right through the stereo calibration)
//   Y = tracker_from_board, or board_marker_from_board when the board is tracked: constant.
// For every capture H_i X C_i = Y (with H_i = board_marker_from_tracker · tracker_from_hand
// when the board moves), so (H_j⁻¹ H_i) X = X (C_j C_i⁻¹).
//
// On the Viking set in ../shared/data (5 stereo dot-grid captures, tracked board) the files are
// tracker_from_marker: read that way the board's implied pose agrees to 0.11° / 0.25 mm across
// the captures (Tsai) and the eyes close to 0.15° / 0.39 mm; read inverted, 3.6° / 4.6 mm. The
// upstream calib.left.handeye.txt is 58° / 562 mm from our X (75° / 284 mm read inverted), and
// the same folder's calib.l2r.txt (72°, 565 mm between the eyes) and results.txt (552.9, 91.7)
// look like a failed run, so it is not used as truth.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/calib/pattern.h"
#include "core/io/calibration.h"

namespace resectar::calib {

struct HandEyeCapture {
  std::string name;
  Eigen::Isometry3d tracker_from_hand = Eigen::Isometry3d::Identity();
  std::optional<Eigen::Isometry3d> tracker_from_board_marker;
  Detection left, right;  // right empty for a mono scope
};

struct HandEyeSolution {
  std::string method;
  Eigen::Isometry3d hand_from_camera = Eigen::Isometry3d::Identity();  // left eye
  Eigen::Isometry3d board_reference_from_board = Eigen::Isometry3d::Identity();  // Y
  double rms_px = 0.0;        // reprojection of every capture's board through H (as the tracker
                              // gave it), X, Y, both eyes; the refinement's own fit, with its
                              // corrected tracker poses, is tighter than this
  double rotation_spread_deg = 0.0;    // of Y_i = H_i X C_i over the captures about their mean
  double translation_spread_mm = 0.0;  // RMS distance of the Y_i origins from their mean
};

struct HandEyeResult {
  std::vector<HandEyeSolution> solutions;  // OpenCV's methods (left eye), the stacked stereo
                                           // Tsai, and the refinement (the last, the answer)
  std::vector<double> leave_one_out_px;    // per capture: its reprojection RMS when left out of
                                           // the refinement [px]
  double closure_rotation_deg = 0.0;       // right eye alone against left eye · left_from_right
  double closure_translation_mm = 0.0;
  bool stereo = false;
  std::vector<int> used;                   // captures with a board pose in the left eye
  std::vector<std::string> notes;
  const HandEyeSolution& best() const { return solutions.back(); }
};

// Poses of the board by PnP (SQPnP + refinement) from a detection; false when it has < 4 points.
bool BoardPose(const Pattern& pattern, const Detection& d, const io::CameraIntrinsics& camera, Eigen::Isometry3d* camera_from_board);

// The noise the refinement weighs: the tracker's per-axis σ and the corners'.
struct HandEyeNoise {
  double tracker_mm = 0.25;
  double tracker_deg = 0.1;
  double image_px = 0.3;
};

// Solves from the captures. Throws base::InputError with fewer than 3 usable captures or when
// the hand hardly rotated (< 2° between every pair: AX = XB is then degenerate).
HandEyeResult SolveHandEye(const Pattern& pattern, const std::vector<HandEyeCapture>& captures, const io::Calibration& calibration,
                           const HandEyeNoise& noise = {});

// AX = XB from absolute poses alone (no images): OpenCV's calibrateHandEye with `method`
// (cv::HandEyeCalibrationMethod). For tests and the first guess.
Eigen::Isometry3d HandEyeFromPoses(const std::vector<Eigen::Isometry3d>& tracker_from_hand,
                                   const std::vector<Eigen::Isometry3d>& camera_from_board, int method);

// Reads a 4×4 text pose (16 numbers, last row 0 0 0 1, orthonormal rotation).
Eigen::Isometry3d ReadPose4x4(const std::filesystem::path& path);

}  // namespace resectar::calib
