// The judge of every end-to-end figure (core/eval/metrics.h), on cases with analytic answers.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/eval/metrics.h"
#include "core/geometry/shapes.h"

namespace resectar::eval::metrics {
namespace {

std::vector<Eigen::Vector3d> Circle(double r, double z, int n, double phase = 0.0) {
  std::vector<Eigen::Vector3d> c;
  for (int i = 0; i < n; ++i) {
    const double a = phase + 2 * M_PI * i / n;
    c.emplace_back(r * std::cos(a), r * std::sin(a), z);
  }
  return c;
}

TEST(SymmetricMean, IdenticalSetsAreZeroAndAShiftedRingIsItsShift) {
  const auto ring = Circle(10, 0, 720);
  EXPECT_DOUBLE_EQ(SymmetricMean(ring, ring), 0.0);
  // The same ring moved 2 mm along its axis: every point is 2 mm from its partner.
  EXPECT_NEAR(SymmetricMean(ring, Circle(10, 2, 720)), 2.0, 1e-9);
  // A concentric ring 1 mm wider, densely sampled: 1 mm (within the sampling's chord error).
  EXPECT_NEAR(SymmetricMean(ring, Circle(11, 0, 720, 0.004)), 1.0, 1e-3);
  // Asymmetric coverage is averaged both ways: {0} vs {0, 10} → (0 + (0 + 10) / 2) / 2 = 2.5.
  EXPECT_DOUBLE_EQ(SymmetricMean(std::vector<Eigen::Vector2d>{{0, 0}},
                                 std::vector<Eigen::Vector2d>{{0, 0}, {10, 0}}),
                   2.5);
  EXPECT_TRUE(std::isinf(SymmetricMean(ring, {})));
}

TEST(DistanceToLine, PerpendicularDistance) {
  EXPECT_DOUBLE_EQ(DistanceToLine({3, 4, 7}, {0, 0, 0}, {0, 0, 1}), 5.0);
  EXPECT_NEAR(DistanceToLine({1, 1, 0}, {0, 0, 0}, {2, 2, 0}), 0.0, 1e-12);
}

TEST(FirstHit, TheNearSideOfASphere) {
  const geometry::TriMesh sphere = geometry::MakeIcosphere(5, 20.0);
  Eigen::Vector3d hit;
  ASSERT_TRUE(FirstHit(sphere, {0, 0, -100}, {0, 0, 0}, &hit));
  // The near pole, within the tessellation's sagitta (< 0.02 mm at this subdivision).
  EXPECT_NEAR(hit.z(), -20.0, 0.05);
  EXPECT_NEAR(hit.head<2>().norm(), 0.0, 1e-6);
  // An oblique ray meets the sphere where the line-sphere intersection says.
  const Eigen::Vector3d eye(60, 0, -80), target(0, 5, 0);
  ASSERT_TRUE(FirstHit(sphere, eye, target, &hit));
  const Eigen::Vector3d d = (target - eye).normalized();
  const double b = eye.dot(d), c = eye.squaredNorm() - 400.0;
  const Eigen::Vector3d expected = eye + (-b - std::sqrt(b * b - c)) * d;
  EXPECT_LT((hit - expected).norm(), 0.1);
  // A ray beside it misses.
  EXPECT_FALSE(FirstHit(sphere, {50, 0, -100}, {50, 0, 0}, &hit));
}

TEST(FitSimilarity, RecoversScaleRotationAndTranslation) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 30);
  Eigen::Matrix3Xd a(3, 12);
  for (int i = 0; i < a.cols(); ++i) a.col(i) = Eigen::Vector3d(n(rng), n(rng), n(rng));
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(10, -4, 250);
  const double s = 14.7;
  Eigen::Matrix3Xd b(3, a.cols());
  for (int i = 0; i < a.cols(); ++i) b.col(i) = s * R * a.col(i) + t;
  const Similarity fit = FitSimilarity(a, b);
  EXPECT_NEAR(fit.scale, s, 1e-9 * s);
  EXPECT_LT((fit.R - R).norm(), 1e-9);
  EXPECT_LT((fit.t - t).norm(), 1e-7);
  EXPECT_LT((fit.Apply(a.col(5)) - b.col(5)).norm(), 1e-7);
  EXPECT_TRUE((fit.Matrix() * a.col(2).homogeneous()).head<3>().isApprox(b.col(2), 1e-9));
}

}  // namespace
}  // namespace resectar::eval::metrics
