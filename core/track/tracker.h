// Rigid tracking-by-detection of the registered organ in the live video (core paper §2.4,
// DESIGN.md §4): a feature database is built once after the registration — ORB features of the
// keyframes, those on the organ with 3D positions from the registered surface (the renderer's
// face id and barycentrics under the keyframe's pose (R_i, s·t_i)), those on the surroundings
// from the scaled SfM points when the organ is fixed relative to them (the paper's study) —
// and every live frame is matched against it on its own (ratio test and mutual check), RANSAC
// PnP gives camera_from_reference and Levenberg-Marquardt refines it. No frame depends on the
// previous one, so tracking comes back by itself after an occlusion, the organ leaving the
// view or a lens-cleaning blackout. A status from inlier count, inlier ratio and reprojection
// error says when the pose must not be used (no overlay is better than a wrong one).
//
// ORB rather than SIFT: the live loop has a 16 ms budget per 1280×720 frame on two cores.
//
// Status: work in progress for issue 7, not used by any command yet. On a keyframe's own frame
// it recovers the true pose; on a 640×360 phantom's live video (closer, more oblique views than
// the exploration) it is confident in 68 % of the frames where the organ is visible, never
// while it is hidden, with rotation errors up to 3° (tests/core/track/tracker_test.cc,
// RESECTAR_TRACKER_LIVE=1). Accepting a lower global inlier ratio (0.1) reaches 79 % but lets
// a 7° error through as confident: the confidence test needs more than these counts.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/tri_mesh.h"
#include "core/io/calibration.h"

namespace resectar::track {

struct FeatureDatabase {
  cv::Mat descriptors;                 // N × 32 (CV_8U, ORB)
  std::vector<Eigen::Vector3d> points; // reference frame [mm]
  std::vector<unsigned char> on_organ; // 1: organ surface, 0: surroundings
  std::vector<int> keyframe;           // the keyframe each came from
  int size() const { return static_cast<int>(points.size()); }
};

struct DatabaseOptions {
  int features_per_keyframe = 1500;
  bool background = true;            // surroundings features (the organ fixed relative to them)
  double background_radius_px = 2.0; // a keypoint takes the SfM point projecting this close
  bool Check() const;
};

// One keyframe: its undistorted image and camera_from_reference [mm].
struct DatabaseView {
  cv::Mat image;
  Eigen::Isometry3d camera_from_reference = Eigen::Isometry3d::Identity();
};

// `organ`: the registered surface in the reference frame; `background`: scaled SfM points in
// the reference frame (may be empty); K of the undistorted keyframes. Throws
// base::InputError when no keyframe gives a feature with a 3D position.
FeatureDatabase BuildFeatureDatabase(const std::vector<DatabaseView>& views, const Eigen::Matrix3d& K,
                                     const geometry::TriMesh& organ, const std::vector<Eigen::Vector3d>& background,
                                     const DatabaseOptions& options = {});

enum class TrackStatus { kTracking, kLowConfidence, kLost };
const char* ToString(TrackStatus s);

struct TrackerOptions {
  int features = 1500;              // ORB features per live frame
  double ratio = 0.8;               // Lowe's ratio test
  double ransac_px = 3.0;           // RANSAC inlier threshold [px]
  int ransac_iterations = 300;
  int guided_max_hamming = 50;      // guided matching: descriptor distance limit [bits of 256]
  // Confidence: tracking needs all of these; low_confidence when a pose was found but one fails.
  int min_inliers = 15;              // RANSAC inliers among the global matches
  double min_inlier_ratio = 0.2;
  int min_guided_inliers = 100;      // inliers after guided matching
  double max_reprojection_px = 2.0;  // RMS over the final inliers
  int min_organ_inliers = 30;        // of the final inliers, on the organ (a pose from the surroundings alone is not enough)
  bool Check() const;
};

struct TrackResult {
  TrackStatus status = TrackStatus::kLost;
  Eigen::Isometry3d camera_from_reference = Eigen::Isometry3d::Identity();
  int keypoints = 0, matches = 0;  // frame keypoints; global matches (ratio test, one-to-one)
  int ransac_inliers = 0;              // of the global matches
  int inliers = 0, organ_inliers = 0;  // after guided matching and refinement
  double inlier_ratio = 0.0;           // RANSAC inliers / global matches
  double reprojection_px = 0.0;        // RMS over the final inliers
};

class Tracker {
 public:
  // `camera`: the live video's intrinsics with its distortion (keypoints are undistorted, the
  // frame is not).
  Tracker(FeatureDatabase database, const io::CameraIntrinsics& camera, const TrackerOptions& options = {});
  ~Tracker();
  Tracker(const Tracker&) = delete;
  Tracker& operator=(const Tracker&) = delete;

  TrackResult Track(const cv::Mat& bgr);
  const FeatureDatabase& database() const { return db_; }

 private:
  struct Impl;
  FeatureDatabase db_;
  io::CameraIntrinsics camera_;
  TrackerOptions options_;
  Impl* impl_;
};

}  // namespace resectar::track
