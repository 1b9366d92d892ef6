// The support plane (support.h): found under an organ resting on a noisy, outlier-ridden tray,
// oriented towards the organ, with the gap of the organ's lowest point; refused, with a
// message, when the cloud has no plane off the organ.
#include "core/reg/support.h"

#include <cmath>
#include <random>

#include <Eigen/Geometry>

#include <gtest/gtest.h>

#include "core/geometry/shapes.h"

namespace resectar::reg {
namespace {

// A 20 mm sphere centred 20.3 mm above the plane z = 0 (so resting 0.3 mm above it), a tray of
// points around it (0.3 mm noise), 20 % outliers, and points on the sphere itself; all in SfM
// units at s0 = 4 mm per unit, then rotated so that the plane is not axis-aligned.
struct Scene {
  geometry::TriMesh organ_mm;
  io::PointCloud cloud;
  Eigen::Matrix3d R;
  Eigen::Vector3d camera;  // above the organ [SfM units]
};
Scene MakeScene(bool with_tray) {
  Scene sc;
  sc.R = Eigen::AngleAxisd(0.6, Eigen::Vector3d(1, 2, 0.5).normalized()).toRotationMatrix();
  sc.organ_mm = geometry::MakeIcosphere(3, 20.0);
  sc.organ_mm.V.col(2).array() += 20.3;
  sc.organ_mm.V = (sc.R * sc.organ_mm.V.transpose()).transpose();
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.3);
  std::uniform_real_distribution<double> u(-80.0, 80.0), uz(0.0, 60.0);
  std::vector<Eigen::Vector3d> pts;
  for (int k = 0; with_tray && k < 6000; ++k) {
    const Eigen::Vector3d p(u(rng), u(rng), noise(rng));
    if (p.head<2>().norm() < 22) continue;
    pts.push_back(p);
  }
  for (int k = 0; k < (with_tray ? 1500 : 100); ++k) pts.emplace_back(u(rng), u(rng), uz(rng));  // outliers
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d d = Eigen::Vector3d(noise(rng), noise(rng), noise(rng)).normalized();
    pts.push_back(Eigen::Vector3d(0, 0, 20.3) + 20.0 * d);
  }
  const double s0 = 4.0;
  sc.camera = sc.R * Eigen::Vector3d(10, -20, 150) / s0;
  sc.cloud.points.resize(static_cast<Eigen::Index>(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) sc.cloud.points.row(static_cast<Eigen::Index>(i)) = (sc.R * pts[i]).transpose() / s0;
  return sc;
}

TEST(SupportPlane, FoundUnderTheOrganOrientedTowardsIt) {
  const Scene sc = MakeScene(true);
  const SupportPlane p = FitSupportPlane(sc.cloud, sc.organ_mm, 4.0, sc.camera);
  ASSERT_TRUE(p.found) << p.message;
  const Eigen::Vector3d n_true = sc.R * Eigen::Vector3d::UnitZ();
  // The normal within 0.5°, pointing to the organ; the plane within 0.1 mm (offset in SfM units).
  EXPECT_GT(p.normal.dot(n_true), std::cos(0.5 * M_PI / 180.0));
  EXPECT_NEAR(4.0 * p.offset, 0.0, 0.1);
  EXPECT_NEAR(p.organ_gap_mm, 0.3, 0.15);
  EXPECT_NEAR(p.rms_mm, 0.3, 0.1);
  EXPECT_GT(p.inliers, 2500);
}

TEST(SupportPlane, NoPlaneOffTheOrganIsSaid) {
  const Scene sc = MakeScene(false);
  const SupportPlane p = FitSupportPlane(sc.cloud, sc.organ_mm, 4.0, sc.camera);
  EXPECT_FALSE(p.found);
  EXPECT_NE(p.message.find("no support in view"), std::string::npos) << p.message;
  io::PointCloud empty;
  EXPECT_FALSE(FitSupportPlane(empty, sc.organ_mm, 4.0, sc.camera).found);
}

}  // namespace
}  // namespace resectar::reg
