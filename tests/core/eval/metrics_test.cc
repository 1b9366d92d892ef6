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

// A camera on a circle, 15 poses per second.
std::vector<Eigen::Isometry3d> Circle(int n, std::vector<double>* times) {
  std::vector<Eigen::Isometry3d> out;
  for (int i = 0; i < n; ++i) {
    const double a = 0.05 * i;
    Eigen::Isometry3d world_from_camera = Eigen::Isometry3d::Identity();
    world_from_camera.linear() = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    world_from_camera.translation() = Eigen::Vector3d(100 * std::cos(a), 100 * std::sin(a), 20 * std::sin(3 * a));
    out.push_back(world_from_camera.inverse());
    times->push_back(i / 15.0);
  }
  return out;
}

TEST(Trajectory, AScaledMovedCopyHasNoErrorAndNoiseShowsAsItsSize) {
  std::vector<double> t;
  const auto truth = Circle(60, &t);
  // The estimate in another frame and at 1/13 the scale (as SfM's): world' = (R w + c) / 13.
  Eigen::Isometry3d M = Eigen::Isometry3d::Identity();
  M.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  M.translation() = Eigen::Vector3d(5, -3, 40);
  std::vector<Eigen::Isometry3d> est;
  for (const auto& T : truth) {
    Eigen::Isometry3d E = T * M.inverse();  // camera_from_world'
    E.translation() /= 13.0;
    est.push_back(E);
  }
  const TrajectoryError e = CompareTrajectories(est, truth, t, true);
  EXPECT_EQ(e.poses, 60);
  EXPECT_NEAR(e.scale, 13.0, 1e-9);
  EXPECT_LT(e.ape_rmse_mm, 1e-9);
  EXPECT_LT(e.rpe_translation_mm_per_s, 1e-9);
  EXPECT_GT(e.rpe_pairs, 40);
  // 0.5 mm of isotropic noise on each centre: an APE near 0.5·√3 ≈ 0.87 mm RMS (less the few
  // degrees of freedom the alignment absorbs).
  std::mt19937 rng(3);
  std::normal_distribution<double> g(0.0, 0.5);
  std::vector<Eigen::Isometry3d> noisy;
  for (const auto& T : truth) {
    Eigen::Isometry3d W = T.inverse();
    W.translation() += Eigen::Vector3d(g(rng), g(rng), g(rng));
    noisy.push_back(W.inverse());
  }
  const TrajectoryError n = CompareTrajectories(noisy, truth, t, false);
  EXPECT_NEAR(n.ape_rmse_mm, 0.5 * std::sqrt(3.0), 0.2);
  EXPECT_LE(n.ape_min_mm, n.ape_median_mm);
  EXPECT_LE(n.ape_median_mm, n.ape_max_mm);
  EXPECT_NEAR(n.scale, 1.0, 0.0);
  // Collinear centres cannot be aligned: no figures.
  std::vector<Eigen::Isometry3d> line;
  for (int i = 0; i < 5; ++i) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = Eigen::Vector3d(i, 0, 0);
    line.push_back(T);
  }
  EXPECT_EQ(CompareTrajectories(line, line, {0, 1, 2, 3, 4}, true).poses, 0);
}

}  // namespace
}  // namespace resectar::eval::metrics
