#include "core/eval/metrics.h"

#include <algorithm>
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

Similarity FitRigid(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  const Eigen::Matrix4d m = Eigen::umeyama(a, b, false);
  Similarity s;
  s.R = m.topLeftCorner<3, 3>();
  s.t = m.topRightCorner<3, 1>();
  return s;
}

TrajectoryError CompareTrajectories(const std::vector<Eigen::Isometry3d>& est, const std::vector<Eigen::Isometry3d>& truth,
                                    const std::vector<double>& times_s, bool with_scale, double rpe_interval_s) {
  TrajectoryError e;
  const int n = static_cast<int>(std::min(est.size(), truth.size()));
  if (n < 3) return e;
  Eigen::Matrix3Xd a(3, n), b(3, n);
  for (int i = 0; i < n; ++i) {
    a.col(i) = est[i].inverse().translation();
    b.col(i) = truth[i].inverse().translation();
  }
  // Collinear centres leave the alignment's rotation about their line free.
  const Eigen::Matrix3Xd centred = b.colwise() - b.rowwise().mean();
  Eigen::JacobiSVD<Eigen::Matrix3Xd> svd(centred, Eigen::ComputeThinU);
  if (svd.singularValues()[1] < 1e-6 * std::max(1e-12, svd.singularValues()[0])) return e;
  const Similarity fit = with_scale ? FitSimilarity(a, b) : FitRigid(a, b);
  e.poses = n;
  e.scale = fit.scale;
  std::vector<double> d(n);
  for (int i = 0; i < n; ++i) d[i] = (fit.Apply(a.col(i)) - b.col(i)).norm();
  double sum = 0, sum2 = 0;
  for (double x : d) {
    sum += x;
    sum2 += x * x;
  }
  e.ape_mean_mm = sum / n;
  e.ape_rmse_mm = std::sqrt(sum2 / n);
  e.ape_std_mm = std::sqrt(std::max(0.0, sum2 / n - e.ape_mean_mm * e.ape_mean_mm));
  std::vector<double> sorted = d;
  std::sort(sorted.begin(), sorted.end());
  e.ape_min_mm = sorted.front();
  e.ape_max_mm = sorted.back();
  e.ape_median_mm = n % 2 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
  // Relative motions, the estimate's translations in the truth's scale.
  auto scaled = [&](const Eigen::Isometry3d& T) {
    Eigen::Isometry3d S = T;
    S.translation() *= fit.scale;
    return S;
  };
  double t2 = 0, r2 = 0;
  for (int i = 0; i < n; ++i) {
    int j = i + 1;
    while (j < n && times_s[j] - times_s[i] < rpe_interval_s) ++j;
    if (j >= n) break;
    const double dt = times_s[j] - times_s[i];
    if (!(dt > 0)) continue;
    // Motions world_i → world_j as camera_i_from_camera_j.
    const Eigen::Isometry3d me = scaled(est[i]) * scaled(est[j]).inverse();
    const Eigen::Isometry3d mt = truth[i] * truth[j].inverse();
    const Eigen::Isometry3d err = mt.inverse() * me;
    t2 += std::pow(err.translation().norm() / dt, 2);
    r2 += std::pow(Eigen::AngleAxisd(err.linear()).angle() * 180.0 / M_PI / dt, 2);
    ++e.rpe_pairs;
  }
  if (e.rpe_pairs > 0) {
    e.rpe_translation_mm_per_s = std::sqrt(t2 / e.rpe_pairs);
    e.rpe_rotation_deg_per_s = std::sqrt(r2 / e.rpe_pairs);
  }
  return e;
}

}  // namespace resectar::eval::metrics
