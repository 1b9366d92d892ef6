// The measures `evaluate` judges every end-to-end figure with (DESIGN.md §6), kept apart so
// that they are tested on cases with analytic answers (tests/core/eval/metrics_test.cc).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/geometry/tri_mesh.h"

namespace resectar::eval::metrics {

// Mean symmetric distance between two point sets: each point to the nearest point of the other
// set, averaged per set, then the two averages averaged. In 3D [mm] (rings) or in the image
// [px]. Infinity when either set is empty.
double SymmetricMean(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b);
double SymmetricMean(const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b);

// Distance of q from the infinite line through a and b.
double DistanceToLine(const Eigen::Vector3d& q, const Eigen::Vector3d& a, const Eigen::Vector3d& b);

// The similarity b ≈ s·R·a + t that best fits corresponding columns in least squares (Umeyama):
// how SfM's scale-free centres are compared with true ones. Needs ≥ 3 non-collinear points.
struct Similarity {
  double scale = 1.0;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Eigen::Vector3d Apply(const Eigen::Vector3d& p) const { return scale * (R * p) + t; }
  Eigen::Matrix4d Matrix() const;
};
Similarity FitSimilarity(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b);
// The same with the scale held at 1 (a rigid fit), for trajectories already in mm.
Similarity FitRigid(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b);

// Trajectory accuracy (issue 18; seed 002 §4 reports the APE of its odometry): estimated
// camera poses against true ones at the same times. APE: the camera centres' distances after
// the estimated trajectory is aligned to the true one (Umeyama: a similarity when the estimate
// has no scale, as SfM's, rigid otherwise). RPE: for each pose and the first one at least
// `rpe_interval_s` later, the error of the estimated relative motion against the true one
// (Sturm et al.'s TUM definition), its translation [mm] and rotation [°], both divided by the
// pair's time gap — errors per second. Poses are camera_from_world; est in its own frame.
struct TrajectoryError {
  int poses = 0;
  double scale = 1.0;  // the alignment's (1 for rigid)
  double ape_rmse_mm = 0, ape_mean_mm = 0, ape_median_mm = 0, ape_std_mm = 0, ape_min_mm = 0, ape_max_mm = 0;
  int rpe_pairs = 0;
  double rpe_translation_mm_per_s = 0;  // RMS
  double rpe_rotation_deg_per_s = 0;    // RMS
};
// Needs ≥ 3 poses with non-collinear centres; fewer gives poses = 0.
TrajectoryError CompareTrajectories(const std::vector<Eigen::Isometry3d>& est, const std::vector<Eigen::Isometry3d>& truth,
                                    const std::vector<double>& times_s, bool with_scale, double rpe_interval_s = 1.0);

}  // namespace resectar::eval::metrics
