// The simulated surgeon's cuts and outcomes (issue 10) on shapes with known answers.
#include "core/eval/surgeon.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/geometry/shapes.h"

namespace resectar::eval {
namespace {

geometry::TriMesh SphereAt(const Eigen::Vector3d& c, double r) {
  geometry::TriMesh m = geometry::MakeIcosphere(3, r);
  m.V.rowwise() += c.transpose();
  return m;
}

TEST(Surgeon, CircularCutOutcomes) {
  const Eigen::Vector3d port(0, 0, 0);
  const geometry::TriMesh tumour = SphereAt({0, 0, 100}, 5.0);
  // A cone through the centre with 10 mm at the tumour: everything inside, 5 mm of clearance.
  const ResectionOutcome a = JudgeResection(CircularCut(port, {0, 0, 100}, 10.0), tumour);
  EXPECT_EQ(a.outcome, Outcome::kNegative);
  EXPECT_NEAR(a.clearance_mm, 5.0, 0.3);  // the cone widens with depth: tan(α) z − r at the sphere's rim
  EXPECT_NEAR(a.axis_miss_mm, 0.0, 1e-9);
  // Aimed 8 mm to the side with 10 mm: a part of the tumour is cut through (contact).
  const ResectionOutcome b = JudgeResection(CircularCut(port, {8, 0, 100}, 10.0), tumour);
  EXPECT_EQ(b.outcome, Outcome::kContact);
  EXPECT_GT(b.inside_fraction, 0.2);
  EXPECT_LT(b.inside_fraction, 0.95);
  EXPECT_NEAR(b.axis_miss_mm, 8.0, 0.1);
  // 30 mm to the side: missed.
  EXPECT_EQ(JudgeResection(CircularCut(port, {30, 0, 100}, 10.0), tumour).outcome, Outcome::kMiss);
  // Behind the port: outside.
  EXPECT_LT(CircularCut(port, {0, 0, 100}, 10.0).Clearance({0, 0, -50}), 0.0);
}

TEST(Surgeon, LoopCutMatchesTheCircularOne) {
  // A ring of 12 points of radius 10 mm at depth 100: the loop cone is the circular one, to the
  // polygon's inscribed radius (cos(15°) of the circle's).
  const Eigen::Vector3d port(0, 0, 0);
  std::vector<Eigen::Vector3d> loop;
  for (int i = 0; i < 12; ++i) loop.emplace_back(10 * std::cos(i * M_PI / 6), 10 * std::sin(i * M_PI / 6), 100);
  const CutCone cut = LoopCut(port, loop);
  EXPECT_NEAR(cut.axis.z(), 1.0, 1e-12);
  EXPECT_NEAR(cut.Clearance({0, 0, 100}), 10 * std::cos(M_PI / 12), 1e-9);
  EXPECT_NEAR(cut.Clearance({0, 0, 200}), 20 * std::cos(M_PI / 12), 1e-9);  // the cone widens with depth
  EXPECT_LT(cut.Clearance({15, 0, 100}), 0.0);
  EXPECT_EQ(JudgeResection(cut, SphereAt({0, 0, 110}, 4.0)).outcome, Outcome::kNegative);
  EXPECT_EQ(JudgeResection(cut, SphereAt({9, 0, 100}, 4.0)).outcome, Outcome::kContact);
  EXPECT_EQ(JudgeResection(cut, SphereAt({40, 0, 100}, 4.0)).outcome, Outcome::kMiss);
}

TEST(Surgeon, DotsLandOnTheSurfaceWithTheHandsJitter) {
  // A sphere of 50 mm seen from 200 mm: the dots aimed at points of its surface land on them
  // without jitter, and spread by about the jitter with it.
  const geometry::TriMesh organ = SphereAt({0, 0, 0}, 50.0);
  Eigen::Isometry3d scene_from_camera = Eigen::Isometry3d::Identity();
  scene_from_camera.translation() = Eigen::Vector3d(0, 0, -200);  // looking along +z
  std::vector<Eigen::Vector3d> targets = {{0, 0, -50}, {20, 0, -std::sqrt(2500.0 - 400)}, {0, -25, -std::sqrt(2500.0 - 625)}};
  std::vector<Eigen::Vector3d> dirs;
  for (const auto& t : targets) dirs.push_back(scene_from_camera.inverse() * t);
  std::mt19937 rng(3);
  const auto exact = MarkDots(organ, scene_from_camera, dirs, 0.0, rng);
  ASSERT_EQ(exact.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) EXPECT_LT((exact[i] - targets[i]).norm(), 0.5);  // the icosphere's facets
  double sum = 0;
  int n = 0;
  for (int k = 0; k < 200; ++k) {
    const auto jittered = MarkDots(organ, scene_from_camera, {dirs[0]}, 2.0, rng);
    ASSERT_EQ(jittered.size(), 1u);
    sum += (jittered[0] - targets[0]).squaredNorm();
    ++n;
  }
  EXPECT_NEAR(std::sqrt(sum / n), 2.0 * std::sqrt(2.0), 0.5);  // two tangential axes of σ = 2 mm
  // A ray past the organ marks nothing.
  EXPECT_TRUE(MarkDots(organ, scene_from_camera, {Eigen::Vector3d(1, 0, 1)}, 0.0, rng).empty());
}

TEST(Surgeon, EvenlyAlongALoop) {
  const std::vector<Eigen::Vector3d> square = {{0, 0, 0}, {10, 0, 0}, {10, 10, 0}, {0, 10, 0}};
  const auto pts = EvenlyAlongLoop(square, 8);
  ASSERT_EQ(pts.size(), 8u);
  for (std::size_t i = 0; i < pts.size(); ++i) EXPECT_NEAR((pts[(i + 1) % 8] - pts[i]).norm(), 5.0, 1e-9);
}

}  // namespace
}  // namespace resectar::eval
