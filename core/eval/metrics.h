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

}  // namespace resectar::eval::metrics
