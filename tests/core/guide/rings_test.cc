// Guidance rings against analytic cases: a spherical margin seen from a port gives the cone
// tangent to it, whose intersection with the organ is known in closed form — a circle on a
// sphere or a plane when the port lies on the axis, a conic section (an ellipse here) on a
// plane when it does not.
#include "core/guide/rings.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/geometry/shapes.h"

namespace resectar::guide {
namespace {

geometry::TriMesh Union(const geometry::TriMesh& a, const geometry::TriMesh& b) {
  geometry::TriMesh m;
  m.V.resize(a.V.rows() + b.V.rows(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.F.rows() + b.F.rows(), 3);
  m.F << a.F, (b.F.array() + static_cast<int>(a.V.rows())).matrix();
  return m;
}

double DistanceToLine(const Eigen::Vector3d& q, const Eigen::Vector3d& a,
                      const Eigen::Vector3d& b) {
  const Eigen::Vector3d u = (b - a).normalized();
  return ((q - a) - (q - a).dot(u) * u).norm();
}

// A closed slab [-a, a]² × [-depth, 0]: its top face is the plane z = 0, normal +z.
geometry::TriMesh Slab(double a, double depth) {
  geometry::TriMesh m;
  m.V.resize(8, 3);
  for (int i = 0; i < 8; ++i)
    m.V.row(i) << (i & 1 ? a : -a), (i & 2 ? a : -a), (i & 4 ? 0.0 : -depth);
  // Outward-facing quads (corner indices by bit: x = 1, y = 2, z = 4), two triangles each.
  const int q[6][4] = {{4, 5, 7, 6}, {0, 2, 3, 1}, {0, 1, 5, 4},
                       {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  m.F.resize(12, 3);
  for (int f = 0; f < 6; ++f) {
    m.F.row(2 * f) << q[f][0], q[f][1], q[f][2];
    m.F.row(2 * f + 1) << q[f][0], q[f][2], q[f][3];
  }
  return m;
}

// Where the tangent line from `port` to the circle (centre c, radius r) in the plane y = 0,
// turned by ±asin(r/|c − port|) from the axis, meets z = 0: the conic's vertices.
double TangentHitX(const Eigen::Vector3d& port, const Eigen::Vector3d& c, double r, double sign) {
  const Eigen::Vector3d u = c - port;
  const double alpha = sign * std::asin(r / u.norm());
  const Eigen::Vector3d d(std::cos(alpha) * u.x() + std::sin(alpha) * u.z(), 0.0,
                          -std::sin(alpha) * u.x() + std::cos(alpha) * u.z());
  return port.x() - port.z() / d.z() * d.x();
}

TEST(GuidanceRing, SphereUnderAPlaneFromAPortOnItsNormalGivesTheAnalyticCircle) {
  const double r = 8, h = 100;
  const Eigen::Vector3d c(0, 0, -15), port(0, 0, h);
  const RingResult ring =
      ComputeGuidanceRing(Slab(150, 60), geometry::MakeIcosphere(6, r, c), port);
  ASSERT_EQ(ring.status, RingStatus::kOk) << ring.message;
  ASSERT_EQ(ring.loops.size(), 1u);
  // The tangent cone's half-angle is asin(r / |port − c|); it meets the plane at h·tan(α).
  const double rho = h * std::tan(std::asin(r / (port - c).norm()));
  for (const Eigen::Vector3d& p : ring.loops[0]) {
    EXPECT_NEAR(p.z(), 0.0, 1e-6);  // on the organ surface
    EXPECT_NEAR(std::hypot(p.x(), p.y()), rho,
                0.06);  // sphere faceting + 1 px of the virtual camera
  }
  EXPECT_NEAR(ring.perimeter_mm, 2 * M_PI * rho, 0.01 * 2 * M_PI * rho);
}

TEST(GuidanceRing, SphereUnderAPlaneFromAnObliquePortGivesTheAnalyticConic) {
  const double r = 8;
  const Eigen::Vector3d c(0, 0, -15), port(70, 0, 100);
  const RingResult ring =
      ComputeGuidanceRing(Slab(150, 60), geometry::MakeIcosphere(6, r, c), port);
  ASSERT_EQ(ring.status, RingStatus::kOk) << ring.message;
  ASSERT_EQ(ring.loops.size(), 1u);
  double x_lo = 1e9, x_hi = -1e9, y_lo = 1e9, y_hi = -1e9;
  for (const Eigen::Vector3d& p : ring.loops[0]) {
    EXPECT_NEAR(p.z(), 0.0, 1e-6);
    // On the tangent cone: every point's ray from the port grazes the sphere.
    EXPECT_NEAR(DistanceToLine(c, port, p), r, 0.06);
    x_lo = std::min(x_lo, p.x());
    x_hi = std::max(x_hi, p.x());
    y_lo = std::min(y_lo, p.y());
    y_hi = std::max(y_hi, p.y());
  }
  // The ellipse's vertices, where the two tangents in the plane of port, centre and normal meet
  // the plane; it is symmetric about y = 0 and longer along x, and its centre is not the foot of
  // the sphere's centre (a circle drawn there would be wrong by millimetres).
  const double a = TangentHitX(port, c, r, +1), b = TangentHitX(port, c, r, -1);
  EXPECT_NEAR(x_lo, std::min(a, b), 0.1);
  EXPECT_NEAR(x_hi, std::max(a, b), 0.1);
  EXPECT_NEAR(y_hi, -y_lo, 0.1);
  EXPECT_GT(x_hi - x_lo, (y_hi - y_lo) + 1.0);
  EXPECT_GT(std::abs(0.5 * (x_lo + x_hi)), 1.0);
}

TEST(GuidanceRing, AxialPortGivesTheAnalyticCircle) {
  const double R = 40, r = 8;
  const Eigen::Vector3d c(0, 0, 20), port(0, 0, 200);
  const RingResult ring =
      ComputeGuidanceRing(geometry::MakeIcosphere(6, R), geometry::MakeIcosphere(5, r, c), port);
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
  const RingResult ring =
      ComputeGuidanceRing(geometry::MakeIcosphere(6, R), geometry::MakeIcosphere(5, r, c), port);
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
  const geometry::TriMesh margin = Union(geometry::MakeIcosphere(4, 5, Eigen::Vector3d(-12, 0, 22)),
                                         geometry::MakeIcosphere(4, 5, Eigen::Vector3d(12, 0, 22)));
  const RingResult ring = ComputeGuidanceRing(geometry::MakeIcosphere(6, 40), margin, {0, 0, 200});
  ASSERT_EQ(ring.status, RingStatus::kOk) << ring.message;
  EXPECT_EQ(ring.loops.size(), 2u);
}

TEST(GuidanceRing, MarginPastTheOrganSilhouetteIsReportedOffOrgan) {
  const RingResult ring =
      ComputeGuidanceRing(geometry::MakeIcosphere(6, 40),
                          geometry::MakeIcosphere(4, 8, Eigen::Vector3d(36, 0, 0)), {0, 0, 200});
  EXPECT_EQ(ring.status, RingStatus::kOffOrgan);
  EXPECT_GT(ring.off_organ_fraction, 0.05);
}

TEST(GuidanceRing, StructureInTheWayIsReportedBlocked) {
  const geometry::TriMesh obstacle = geometry::MakeIcosphere(4, 4, Eigen::Vector3d(0, 0, 42));
  const RingResult ring = ComputeGuidanceRing(
      geometry::MakeIcosphere(6, 40), geometry::MakeIcosphere(4, 8, Eigen::Vector3d(0, 0, 20)),
      {0, 0, 200}, {&obstacle});
  EXPECT_EQ(ring.status, RingStatus::kBlocked);
  EXPECT_GT(ring.blocked_fraction, 0.1);
  EXPECT_FALSE(ring.loops.empty());
}

TEST(GuidanceRing, PortInsideTheMarginHasNoRing) {
  const RingResult ring =
      ComputeGuidanceRing(geometry::MakeIcosphere(6, 40),
                          geometry::MakeIcosphere(4, 8, Eigen::Vector3d(0, 0, 20)), {0, 0, 21});
  EXPECT_EQ(ring.status, RingStatus::kNoRegion);
  EXPECT_TRUE(ring.loops.empty());
}

}  // namespace
}  // namespace resectar::guide
