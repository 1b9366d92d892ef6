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
// Per frame: ORB in two image stripes in parallel; then the prior path — guided matching of the
// database around the last confident pose moved on by the last frame-to-frame motion, refined
// with a shrinking reprojection threshold instead of RANSAC — and, only when that gives no
// confident pose, the global path: exact 2-nearest-neighbour search over the whole database
// (hamming.h), ratio test, one-to-one, RANSAC PnP (AP3P), refinement. Both end with two rounds
// of guided matching and refinement, and the same confidence test. The prior only chooses where
// to look: every pose is computed against the database alone, so there is no drift, and a lost
// frame clears it (recovery needs the global path, as the paper's per-frame detection).
//
// Measured on the sample case's live video (1280×720, 300 frames; `resectar track`, 2 cores):
// the analytic sample gave 97.6–98.8 % of the frames where the organ is visible tracked with
// confidence; the CalculiX sample (since issue 11) 73–80 % over 10 runs of its pipeline (COLMAP
// varies between runs), because its live video spends 70 frames on a side of the organ the
// exploration never saw (≥ 30° and 70 mm from every exploration camera); none while hidden,
// rotation error p95 0.19°, ring shift from the tracking alone ≤ 7.4 px. On two other
// analytic phantoms (seeds 2, 3) 95 % and 98 %, with rotation errors ≤ 0.9°.
#pragma once

#include <memory>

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
  std::vector<Eigen::Vector3f> points_f;  // `points` in single precision (filled by Tracker)
  std::vector<int> place;  // features within TrackerOptions::place_radius_mm share an id (filled by Tracker)
  int size() const { return static_cast<int>(points.size()); }
};

struct DatabaseOptions {
  int features_per_keyframe = 1500;
  int detect_max_width = 1280;       // features are detected on the image downscaled to at most this width [px]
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
  int features = 1000;              // ORB features per live frame
  int detect_max_width = 1280;      // detection on the frame downscaled to at most this width [px]
  // The previous confident pose as a prior: guided matching around it first, the global
  // matching only when that gives no confident pose. Every pose is still checked against the
  // database alone (no drift); false: every frame matched globally (the paper's form).
  bool use_prior = true;
  double prior_radius_px = 20.0;    // search radius around the prior's projections [px, full resolution]
                                    // (the prior is the last pose moved on by the last frame-to-frame motion)
  double ratio = 0.8;               // Lowe's ratio test, against the nearest feature of another place
  double place_radius_mm = 2.0;     // database features this close are one place (seen from several keyframes)
  double ransac_px = 3.0;           // RANSAC inlier threshold [px]
  int ransac_iterations = 300;
  int global_queries = 1000;        // the global matching uses the strongest keypoints only
  int guided_max_hamming = 50;      // guided matching: descriptor distance limit [bits of 256]
  int prior_max_hamming = 40;       // stricter for the prior's wider search
  // Confidence: tracking needs all of these; low_confidence when a pose was found but one fails.
  // RANSAC among the global matches only proposes a pose; the guided inliers, organ inliers and
  // RMS below verify it. On repetitive tissue texture few global matches survive the ratio
  // test (8 of 86 at a pose that then gathered 129 guided inliers at 1.8 px): with 15 and
  // 0.2 here a FEM phantom tracked 55 % of its visible frames, with 6 and 0.05 74 %, no
  // confident pose off by more than 0.6° or 0.9 mm on either phantom measured.
  int min_inliers = 6;               // RANSAC inliers among the global matches
  double min_inlier_ratio = 0.05;
  // 130 rather than 100: on the sample (10 runs of its pipeline) the confident poses with 100–129
  // inliers were the ones whose rings strayed most (up to 16.7 px and 1.3 mm from where the
  // true pose puts them, the limit of `evaluate`'s wrong pose being 20 px or 5 mm), all in the
  // views the exploration never saw; at 130 the worst is 7.4 px, success 0.73–0.80 of the
  // visible frames instead of 0.76–0.82.
  int min_guided_inliers = 130;      // inliers after guided matching
  double max_reprojection_px = 2.0;  // RMS over the final inliers
  int min_organ_inliers = 20;        // of the final inliers, on the organ (a pose from the surroundings alone is not enough)
  // PoseSigmaPx of the final inliers: measured 0.16 median, 0.29 at most over the sample's
  // confident frames; a safety net for degenerate inlier sets, not a gate that trims the sample.
  double max_pose_sigma_px = 1.0;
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
  double pose_sigma_px = 0.0;          // the pose's uncertainty at the organ inliers' centroid [px, 1σ, worst direction]
  bool from_prior = false;             // found by the prior path
};

// One live frame's features: keypoints [px, distorted, full resolution], ORB descriptors, the
// undistorted positions and a grid over them.
struct FrameFeatures {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  std::vector<cv::Point2f> undistorted;  // [px]
  // A grid over the undistorted positions, cells of `cell` px, in compressed rows: the
  // keypoints of cell c are cell_keypoints[cell_start[c] .. cell_start[c + 1]), their
  // positions cell_xy[2·i], cell_xy[2·i + 1] in the same order.
  int cell = 16, grid_width = 0, grid_height = 0;
  std::vector<int> cell_start, cell_keypoints;
  std::vector<float> cell_xy;
};

// The pose's uncertainty where the guidance is drawn: the inliers' reprojection Jacobian with
// respect to a left se(3) perturbation of camera_from_reference gives the information matrix
// H = Σ JᵀJ / σ² (σ: their RMS `rms_px`, at least 0.5 px); returned is the standard deviation
// [px] of the projection of `point` (reference frame; the tracker passes the middle of the
// organ's database points in view) under H⁻¹, along its worst image direction; ∞ when H is
// singular or `point` is behind the camera. Inliers packed into one corner of the image fit
// to 2 px and still leave the organ's overlay across the image free to slide; this says so.
double PoseSigmaPx(const Eigen::Isometry3d& camera_from_reference, const std::vector<Eigen::Vector3d>& inliers,
                   const Eigen::Matrix3d& K, double rms_px, const Eigen::Vector3d& point);

class Tracker {
 public:
  // `camera`: the live video's intrinsics with its distortion (keypoints are undistorted, the
  // frame is not).
  Tracker(FeatureDatabase database, const io::CameraIntrinsics& camera, const TrackerOptions& options = {});
  ~Tracker();
  Tracker(const Tracker&) = delete;
  Tracker& operator=(const Tracker&) = delete;

  // Tracks one frame (BGR or gray, distorted as recorded): Match(Detect(frame)). Uses the
  // previous confident pose as a prior when options.use_prior; Reset() forgets it.
  TrackResult Track(const cv::Mat& bgr);
  void Reset();
  // The two halves, for a pipeline: Detect may run on another thread than Match (one thread at
  // a time each); Match uses and updates the prior.
  FrameFeatures Detect(const cv::Mat& bgr) const;
  TrackResult Match(const FrameFeatures& features);
  const FeatureDatabase& database() const { return db_; }

 private:
  struct Impl;
  FeatureDatabase db_;
  io::CameraIntrinsics camera_;
  TrackerOptions options_;
  std::unique_ptr<Impl> impl_;  // owned: a throwing constructor frees it
};

}  // namespace resectar::track
