// Guidance rings against analytic cases: a spherical margin inside a spherical organ seen from
// a port gives a cone whose intersection with the organ is known in closed form.
#include "core/guide/rings.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/geometry/shapes.h"

namespace resectar::guide {
namespace {

geometry::TriMesh Sphere(double r, const Eigen::Vector3d& c, int level) {
  geometry::TriMesh m = geometry::MakeIcosphere(level, r);
  m.V = m.V.rowwise() + c.transpose();
  return m;
}

geometry::TriMesh Union(const geometry::TriMesh& a, const geometry::TriMesh& b) {
  geometry::TriMesh m;
  m.V.resize(a.V.rows() + b.V.rows(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.F.rows() + b.F.rows(), 3);
  m.F << a.F, (b.F.array() + static_cast<int>(a.V.rows())).matrix();
  return m;
}

double DistanceToLine(const Eigen::Vector3d& q, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d u = (b - a).normalized();
  return ((q - a) - (q - a).dot(u) * u).norm();
}

TEST(GuidanceRing, AxialPortGivesTheAnalyticCircle) {
  const double R = 40, r = 8;
  const Eigen::Vector3d c(0, 0, 20), port(0, 0, 200);
  const RingResult ring = ComputeGuidanceRing(Sphere(R, Eigen::Vector3d::Zero(), 6), Sphere(r, c, 5), port);
  ASSERT_EQ(ring.status, RingStatus::kOk) << ring.message;
  ASSERT_EQ(ring.loops.size(), 1u);
  // The cone from the port tangent to the margin, cut by the organ sphere.
  const double d = (port - c).norm(), alpha = std::asin(r / d);
  const double t = port.z() * std::cos(alpha) -
                   std::sqrt(std::pow(port.z() * std::cos(alpha), 2) - port.z() * port.z() + R * R);
  const double rho = t * std::sin(alpha);
  for (const Eigen::Vector3d& p : ring.loops[0]) {
    EXPECT_NEAR(std::hypot(p.x(), p.y()), rho, 0.08);  // faceting of the spheres + 1 px
    EXPECT_NEAR(p.norm(), R, 0.05);                    // on the organ surface
    EXPECT_GT(p.z(), 0);                               // on the side that faces the port
  }
  EXPECT_NEAR(ring.perimeter_mm, 2 * M_PI * rho, 0.05 * rho);
}

TEST(GuidanceRing, ObliquePortRingIsTheTangentConeOnTheOrgan) {
  const double R = 40, r = 6;
  const Eigen::Vector3d c(10, -5, 25), port(-90, 60, 150);
  const RingResult ring = ComputeGuidanceRing(Sphere(R, Eigen::Vector3d::Zero(), 6), Sphere(r, c, 5), port);
  ASSERT_EQ(ring.status, RingStatus::kOk) << ring.message;
  ASSERT_EQ(ring.loops.size(), 1u);
  double lo = 1e9, hi = 0;
  for (const Eigen::Vector3d& p : ring.loops[0]) {
    EXPECT_NEAR(p.norm(), R, 0.05);
    // Every ring point's ray from the port grazes the margin.
    EXPECT_NEAR(DistanceToLine(c, port, p), r, 0.1);
    lo = std::min(lo, (p - c).norm());
    hi = std::max(hi, (p - c).norm());
  }
  EXPECT_GT(hi - lo, 0.5) << "an oblique port gives an elongated ring, not a circle";
  // Points spaced as asked.
  const auto& l = ring.loops[0];
  for (std::size_t i = 0; i < l.size(); ++i) EXPECT_LT((l[(i + 1) % l.size()] - l[i]).norm(), 0.8);
}

TEST(GuidanceRing, TwoLobesGiveTwoLoops) {
  const geometry::TriMesh margin = Union(Sphere(5, {-12, 0, 22}, 4), Sphere(5, {12, 0, 22}, 4));
  const RingResult ring = ComputeGuidanceRing(Sphere(40, Eigen::Vector3d::Zero(), 6), margin, {0, 0, 200});
  ASSERT_EQ(ring.status, RingStatus::kOk) << ring.message;
  EXPECT_EQ(ring.loops.size(), 2u);
}

TEST(GuidanceRing, MarginPastTheOrganSilhouetteIsReportedOffOrgan) {
  const RingResult ring =
      ComputeGuidanceRing(Sphere(40, Eigen::Vector3d::Zero(), 6), Sphere(8, {36, 0, 0}, 4), {0, 0, 200});
  EXPECT_EQ(ring.status, RingStatus::kOffOrgan);
  EXPECT_GT(ring.off_organ_fraction, 0.05);
}

TEST(GuidanceRing, StructureInTheWayIsReportedBlocked) {
  const geometry::TriMesh obstacle = Sphere(4, {0, 0, 42}, 4);
  const RingResult ring = ComputeGuidanceRing(Sphere(40, Eigen::Vector3d::Zero(), 6), Sphere(8, {0, 0, 20}, 4),
                                              {0, 0, 200}, {&obstacle});
  EXPECT_EQ(ring.status, RingStatus::kBlocked);
  EXPECT_GT(ring.blocked_fraction, 0.1);
  EXPECT_FALSE(ring.loops.empty());
}

TEST(GuidanceRing, PortInsideTheMarginHasNoRing) {
  const RingResult ring =
      ComputeGuidanceRing(Sphere(40, Eigen::Vector3d::Zero(), 6), Sphere(8, {0, 0, 20}, 4), {0, 0, 21});
  EXPECT_EQ(ring.status, RingStatus::kNoRegion);
  EXPECT_TRUE(ring.loops.empty());
}

}  // namespace
}  // namespace resectar::guide
