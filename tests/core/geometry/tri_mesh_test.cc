#include <cmath>

#include <gtest/gtest.h>

#include "core/geometry/shapes.h"
#include "core/geometry/tri_mesh.h"

namespace resectar::geometry {
namespace {

TEST(AnalyzeMesh, IcosphereIsClosedOrientedAndHasTheRightVolume) {
  const TriMesh m = MakeIcosphere(4, 10.0);
  const MeshStats s = AnalyzeMesh(m);
  EXPECT_EQ(s.num_faces, 20 * 256);
  EXPECT_EQ(s.num_vertices, 10 * 256 + 2);  // Euler: V = F/2 + 2
  EXPECT_TRUE(s.closed);
  EXPECT_TRUE(s.manifold);
  EXPECT_TRUE(s.oriented);
  EXPECT_EQ(s.num_components, 1);
  // The inscribed polyhedron is slightly smaller than the sphere: within 0.5 %.
  const double sphere = 4.0 / 3.0 * M_PI * 1000.0;
  EXPECT_GT(s.signed_volume, 0.0);
  EXPECT_NEAR(s.signed_volume / sphere, 1.0, 5e-3);
  EXPECT_NEAR(s.area / (4 * M_PI * 100.0), 1.0, 5e-3);
  EXPECT_NEAR(s.extent().maxCoeff(), 20.0, 1e-9);
}

TEST(AnalyzeMesh, DetectsHolesFlipsAndPieces) {
  TriMesh m = MakeIcosphere(2);
  // Remove one triangle: 3 boundary edges.
  TriMesh open = m;
  open.F.conservativeResize(m.F.rows() - 1, 3);
  MeshStats s = AnalyzeMesh(open);
  EXPECT_FALSE(s.closed);
  EXPECT_EQ(s.num_boundary_edges, 3);
  // Flip one triangle: its three edges are misoriented.
  TriMesh flipped = m;
  std::swap(flipped.F(0, 1), flipped.F(0, 2));
  s = AnalyzeMesh(flipped);
  EXPECT_TRUE(s.closed);
  EXPECT_FALSE(s.oriented);
  EXPECT_EQ(s.num_misoriented_edges, 3);
  // Inside-out sphere: negative volume.
  TriMesh inverted = m;
  inverted.F.col(1).swap(inverted.F.col(2));
  EXPECT_LT(AnalyzeMesh(inverted).signed_volume, 0.0);
  // Two spheres: two pieces.
  TriMesh two;
  const TriMesh b = MakeIcosphere(1, 1.0, {5, 0, 0});
  const TriMesh a = MakeIcosphere(2);
  two.V.resize(a.V.rows() + b.V.rows(), 3);
  two.V << a.V, b.V;
  two.F.resize(a.F.rows() + b.F.rows(), 3);
  two.F << a.F, (b.F.array() + static_cast<int>(a.V.rows())).matrix();
  s = AnalyzeMesh(two);
  EXPECT_EQ(s.num_components, 2);
  EXPECT_EQ(s.component_faces[0], a.num_faces());
  // A fin: a third triangle on an existing edge is non-manifold.
  TriMesh fin = m;
  fin.V.conservativeResize(m.V.rows() + 1, 3);
  fin.V.row(m.V.rows()) << 3, 3, 3;
  fin.F.conservativeResize(m.F.rows() + 1, 3);
  fin.F.row(m.F.rows()) << m.F(0, 0), m.F(0, 1), static_cast<int>(m.V.rows());
  s = AnalyzeMesh(fin);
  EXPECT_FALSE(s.manifold);
  EXPECT_EQ(s.num_nonmanifold_edges, 1);
}

TEST(KidneyBean, IsAClosedBeanOfTheRequestedSize) {
  const TriMesh m = MakeKidneyBean({55.0, 30.0, 22.5}, 4);
  const MeshStats s = AnalyzeMesh(m);
  EXPECT_TRUE(s.closed);
  EXPECT_TRUE(s.oriented);
  EXPECT_GT(s.signed_volume, 0.0);
  EXPECT_NEAR(s.extent().x(), 110.0, 1.0);
  EXPECT_NEAR(s.extent().z(), 45.0, 1.0);
  EXPECT_GT(s.extent().y(), 50.0);
  EXPECT_LT(s.extent().y(), 70.0);
  // Not an ellipsoid: the hilum side (−y) is concave. Mid-organ vertices on that side stay
  // well inside the poles' reach in −y (≥ 5 mm; 6.7 mm as built), which no ellipsoid allows.
  double hilum_y = 1e9;  // the lowest mid-organ vertex on the hilum side
  for (int i = 0; i < m.num_vertices(); ++i) {
    if (std::abs(m.V(i, 0)) < 4.0 && std::abs(m.V(i, 2)) < 4.0 && m.V(i, 1) < 0) {
      hilum_y = std::min(hilum_y, m.V(i, 1));
    }
  }
  ASSERT_LT(hilum_y, 0.0);
  EXPECT_GT(hilum_y, s.bbox_min.y() + 5.0);
}

TEST(UnitsHint, FlagsMetresAndMicrometres) {
  EXPECT_EQ(UnitsHint(110.0), "");
  EXPECT_EQ(UnitsHint(4.0), "");
  EXPECT_NE(UnitsHint(0.11).find("metres"), std::string::npos);
  EXPECT_NE(UnitsHint(10000.0).find("micrometres"), std::string::npos);
  // 6 mm is a plausible tumour but not a whole organ (the SOFA liver is in decimetres).
  EXPECT_EQ(UnitsHint(6.0), "");
  EXPECT_NE(UnitsHint(6.0, /*whole_organ=*/true).find("centimetres"), std::string::npos);
  EXPECT_EQ(UnitsHint(110.0, /*whole_organ=*/true), "");
}

}  // namespace
}  // namespace resectar::geometry
