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
