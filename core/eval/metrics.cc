#include "core/eval/metrics.h"

#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include "core/geometry/rasterizer.h"

namespace resectar::eval::metrics {

namespace {
template <typename Point>
double SymmetricMeanImpl(const std::vector<Point>& a, const std::vector<Point>& b) {
  if (a.empty() || b.empty()) return std::numeric_limits<double>::infinity();
  auto one = [](const std::vector<Point>& x, const std::vector<Point>& y) {
    double sum = 0;
    for (const auto& p : x) {
      double best = std::numeric_limits<double>::infinity();
      for (const auto& q : y) best = std::min(best, (p - q).squaredNorm());
      sum += std::sqrt(best);
    }
    return sum / static_cast<double>(x.size());
  };
  return 0.5 * (one(a, b) + one(b, a));
}
}  // namespace

double SymmetricMean(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  return SymmetricMeanImpl(a, b);
}
double SymmetricMean(const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b) {
  return SymmetricMeanImpl(a, b);
}

double DistanceToLine(const Eigen::Vector3d& q, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d u = (b - a).normalized();
  return ((q - a) - (q - a).dot(u) * u).norm();
}

Eigen::Matrix4d Similarity::Matrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = scale * R;
  m.topRightCorner<3, 1>() = t;
  return m;
}

Similarity FitSimilarity(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  const Eigen::Matrix4d m = Eigen::umeyama(a, b, true);
  Similarity s;
  s.scale = std::cbrt(m.topLeftCorner<3, 3>().determinant());
  s.R = m.topLeftCorner<3, 3>() / s.scale;
  s.t = m.topRightCorner<3, 1>();
  return s;
}

}  // namespace resectar::eval::metrics
