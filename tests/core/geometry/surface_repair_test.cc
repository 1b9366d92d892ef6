#include <cmath>

#include <Eigen/Geometry>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/geometry/shapes.h"
#include "core/geometry/surface_ops.h"
#include "core/geometry/surface_repair.h"

namespace resectar::geometry {
namespace {

TriMesh Cube(double a) {
  TriMesh m;
  m.V.resize(8, 3);
  for (int c = 0; c < 8; ++c) m.V.row(c) << a * (c & 1), a * ((c >> 1) & 1), a * ((c >> 2) & 1);
  m.F.resize(12, 3);
  m.F << 0, 2, 1, 1, 2, 3, 4, 5, 6, 5, 7, 6, 0, 1, 4, 1, 5, 4, 2, 6, 3, 3, 6, 7, 0, 4, 2, 2, 4, 6,
      1, 3, 5, 3, 7, 5;
  return m;
}

TriMesh Join(const TriMesh& a, const TriMesh& b) {
  TriMesh m;
  m.V.resize(a.V.rows() + b.V.rows(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.F.rows() + b.F.rows(), 3);
  m.F << a.F, (b.F.array() + static_cast<int>(a.V.rows())).matrix();
  return m;
}

void ExpectRepairFails(const TriMesh& m, const std::string& phrase) {
  try {
    RepairSurface(m, "organ.stl", {}, nullptr);
    ADD_FAILURE() << "no error, expected: " << phrase;
  } catch (const base::InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("organ.stl: ", 0), 0u) << e.what();
    EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
  }
}

TEST(RepairSurface, CubeIsClosedOutwardAndUnchanged) {
  ASSERT_GT(AnalyzeMesh(Cube(10)).signed_volume, 0);
  RepairReport r;
  const TriMesh m = RepairSurface(Cube(10), "cube", {}, &r);
  EXPECT_TRUE(r.Actions().empty());
  EXPECT_NEAR(AnalyzeMesh(m).signed_volume, 1000.0, 1e-9);
}

TEST(RepairSurface, FixesWhatIsSafeToFix) {
  TriMesh m = MakeIcosphere(3, 20.0);
  // Inside out with one triangle flipped back, a tiny separate piece, and two small holes: big
  // triangle 10 replaced by a duplicate of a small-piece triangle, big triangle 20 removed.
  m.F.col(1).swap(m.F.col(2));
  std::swap(m.F(5, 1), m.F(5, 2));
  TriMesh holed = Join(m, MakeIcosphere(0, 0.5, {50, 0, 0}));
  holed.F.row(10) = holed.F.row(holed.F.rows() - 1);
  holed.F.row(20) = holed.F.row(holed.F.rows() - 2);
  holed.F.conservativeResize(holed.F.rows() - 2, 3);
  RepairReport r;
  const TriMesh fixed = RepairSurface(holed, "organ.stl", {}, &r);
  const MeshStats s = AnalyzeMesh(fixed);
  EXPECT_TRUE(s.closed);
  EXPECT_TRUE(s.oriented);
  EXPECT_EQ(s.num_components, 1);
  EXPECT_GT(s.signed_volume, 0.99 * 4.0 / 3.0 * M_PI * 8000);
  EXPECT_TRUE(r.reoriented);
  EXPECT_TRUE(r.orientation_fixed);
  EXPECT_EQ(r.removed_pieces, 1);
  EXPECT_GE(r.filled_holes, 1);
  EXPECT_FALSE(r.Actions().empty());
}

// Defects real segmentation exports carry (issue 8): each alone, then all together, must be
// repaired — not refused — and the result is the clean sphere: closed, outward, its volume kept.
TriMesh WithTinyPieces(TriMesh m) {
  for (int k = 0; k < 3; ++k) m = Join(m, MakeIcosphere(0, 0.4, {40.0 + 5 * k, 0, 0}));
  return m;
}
TriMesh WithHoles(TriMesh m) {  // three single-triangle holes: a handful of boundary edges
  TriMesh out;
  out.V = m.V;
  out.F.resize(m.F.rows() - 3, 3);
  for (Eigen::Index f = 0, k = 0; f < m.F.rows(); ++f) {
    if (f == 7 || f == 300 || f == 901) continue;
    out.F.row(k++) = m.F.row(f);
  }
  return out;
}
TriMesh WithFin(TriMesh m) {  // one triangle on an existing edge: that edge has 3 triangles
  const int a = m.F(100, 0), b = m.F(100, 1);
  const Eigen::Vector3d tip = 1.3 * (m.V.row(a) + m.V.row(b)).transpose() / 2;
  m.V.conservativeResize(m.V.rows() + 1, 3);
  m.V.row(m.V.rows() - 1) = tip.transpose();
  m.F.conservativeResize(m.F.rows() + 1, 3);
  m.F.row(m.F.rows() - 1) << a, b, static_cast<int>(m.V.rows() - 1);
  return m;
}
TriMesh WithTouchingSheet(TriMesh m) {  // a small closed sheet sharing one vertex of the surface
  int top = 0;
  m.V.col(2).maxCoeff(&top);
  const Eigen::Vector3d p = m.V.row(top).transpose();
  TriMesh tet;
  tet.V.resize(4, 3);
  tet.V << p.transpose(), (p + Eigen::Vector3d(1, 0, 1)).transpose(), (p + Eigen::Vector3d(-1, 1, 1)).transpose(),
      (p + Eigen::Vector3d(0, -1, 1.2)).transpose();
  tet.F.resize(4, 3);
  tet.F << 0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3;
  TriMesh joined = Join(m, tet);
  // The tetrahedron's first vertex is the surface's vertex itself (shared, not a copy).
  for (Eigen::Index f = m.F.rows(); f < joined.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (joined.F(f, k) == m.V.rows()) joined.F(f, k) = top;
  return joined;
}

TEST(RepairSurface, RepairsTheDefectsOfRealSegmentationExports) {
  const TriMesh sphere = MakeIcosphere(3, 20.0);
  const double volume = AnalyzeMesh(sphere).signed_volume;
  struct Case {
    const char* name;
    TriMesh mesh;
  };
  const std::vector<Case> cases = {
      {"tiny pieces", WithTinyPieces(sphere)},
      {"boundary edges", WithHoles(sphere)},
      {"non-manifold edge", WithFin(sphere)},
      {"vertex shared by two sheets", WithTouchingSheet(sphere)},
      {"all together", WithTinyPieces(WithTouchingSheet(WithFin(WithHoles(sphere))))},
  };
  for (const Case& c : cases) {
    ASSERT_FALSE(AnalyzeMesh(c.mesh).closed && c.mesh.F.rows() == sphere.F.rows()) << c.name;
    RepairReport r;
    TriMesh fixed;
    try {
      fixed = RepairSurface(c.mesh, "organ.stl", {}, &r);
    } catch (const base::Error& e) {
      ADD_FAILURE() << c.name << ": refused: " << e.what();
      continue;
    }
    const MeshStats st = AnalyzeMesh(fixed);
    EXPECT_TRUE(st.closed) << c.name;
    EXPECT_EQ(st.num_components, 1) << c.name;
    // Filled holes are flat patches: the volume changes by well under 1 %.
    EXPECT_NEAR(st.signed_volume, volume, 0.01 * volume) << c.name;
    EXPECT_FALSE(r.Actions().empty()) << c.name << ": the repair must be reported";
  }
}

TEST(RepairSurface, RefusesWhatIsNotSafe) {
  // A large hole.
  TriMesh open = MakeIcosphere(3, 20.0);
  std::vector<int> keep;
  for (int f = 0; f < open.num_faces(); ++f) {
    const Eigen::Vector3d c = (open.V.row(open.F(f, 0)) + open.V.row(open.F(f, 1)) + open.V.row(open.F(f, 2))) / 3;
    if (c.z() < 15.0) keep.push_back(f);
  }
  TriMesh cut;
  cut.V = open.V;
  cut.F.resize(static_cast<Eigen::Index>(keep.size()), 3);
  for (std::size_t i = 0; i < keep.size(); ++i) cut.F.row(i) = open.F.row(keep[i]);
  ExpectRepairFails(cut, "open");
  // Two big pieces.
  ExpectRepairFails(Join(MakeIcosphere(2, 10), MakeIcosphere(2, 10, {50, 0, 0})), "separate pieces");
  // Self-intersection: one vertex pulled through the opposite side.
  TriMesh dented = MakeIcosphere(2, 10.0);
  int top = 0;
  dented.V.col(2).maxCoeff(&top);
  dented.V.row(top) << 0, 0, -25;
  ExpectRepairFails(dented, "intersects itself");
  // Two overlapping spheres as one piece is impossible to build simply; overlapping pieces of
  // equal size are caught as separate pieces above.
}

TEST(SurfaceQuery, InsideAndDistance) {
  const SurfaceQuery q(Cube(10));
  EXPECT_TRUE(q.Inside({5, 5, 5}));
  EXPECT_FALSE(q.Inside({15, 5, 5}));
  EXPECT_NEAR(q.Distance({15, 5, 5}), 5.0, 1e-12);
  EXPECT_NEAR(q.SignedDistance({5, 5, 3}), -3.0, 1e-12);
  EXPECT_TRUE(q.BoxTouchesSurface({9, 9, 9}, {11, 11, 11}));
  EXPECT_FALSE(q.BoxTouchesSurface({4, 4, 4}, {6, 6, 6}));
}

TEST(SurfaceQuery, ClosestPointWithFaceAndBarycentrics) {
  const TriMesh cube = Cube(10);
  const SurfaceQuery q(cube);
  for (const Eigen::Vector3d p : {Eigen::Vector3d(15, 3, 4), Eigen::Vector3d(2, 7, -6), Eigen::Vector3d(5, 5, 5.5),
                                  Eigen::Vector3d(13, 14, 3)}) {
    const SurfaceQuery::ClosestHit h = q.Closest(p);
    ASSERT_GE(h.face, 0);
    ASSERT_LT(h.face, cube.num_faces());
    EXPECT_NEAR((h.point - p).norm(), q.Distance(p), 1e-12);
    EXPECT_NEAR(h.bary.sum(), 1.0, 1e-12);
    EXPECT_GE(h.bary.minCoeff(), -1e-12);
    // The point is the face's vertices combined with the barycentrics.
    Eigen::Vector3d combined = Eigen::Vector3d::Zero();
    for (int k = 0; k < 3; ++k) combined += h.bary[k] * cube.V.row(cube.F(h.face, k)).transpose();
    EXPECT_LT((combined - h.point).norm(), 1e-9);
  }
  EXPECT_NEAR(q.Closest({15, 3, 4}).point.x(), 10.0, 1e-12);
  EXPECT_NEAR(q.Closest({13, 14, 3}).point.y(), 10.0, 1e-12);  // the edge x = y = 10
}

// The safe margin must be the true offset: for a cube of side a the offset volume is
// a³ + 6a²w + 3πaw² + 4πw³/3 (faces, quarter-cylinder edges, sphere-octant corners).
TEST(OffsetSurface, CubeAndSphereVolumesWithinTwoPercent) {
  const double a = 8.0, w = 5.0;
  const TriMesh cube = OffsetSurface(Cube(a), w);
  const double exact_cube = a * a * a + 6 * a * a * w + 3 * M_PI * a * w * w + 4 * M_PI * w * w * w / 3;
  const MeshStats cs = AnalyzeMesh(cube);
  EXPECT_TRUE(cs.closed);
  EXPECT_NEAR(std::abs(cs.signed_volume) / exact_cube, 1.0, 0.02);
  // A normal push of the 8 corners would give the cube of side a + 2w√3-ish, far off:
  EXPECT_GT(std::abs(std::pow(a + 2 * w, 3) - exact_cube) / exact_cube, 0.1);
  const double r = 4.0;
  const TriMesh ball = OffsetSurface(MakeIcosphere(4, r), w);
  const double exact_ball = 4.0 / 3.0 * M_PI * std::pow(r + w, 3);
  EXPECT_NEAR(std::abs(AnalyzeMesh(ball).signed_volume) / exact_ball, 1.0, 0.02);
}

TEST(SurfaceFromLabels, BallKeepsItsVolume) {
  // A ball of radius 10 voxels of 1.5 mm, in a rotated frame.
  const Eigen::Vector3i size(30, 30, 30);
  std::vector<std::int32_t> v(27000, 0);
  int count = 0;
  for (int k = 0; k < 30; ++k)
    for (int j = 0; j < 30; ++j)
      for (int i = 0; i < 30; ++i)
        if ((Eigen::Vector3d(i, j, k) - Eigen::Vector3d::Constant(14.5)).norm() < 10.0) {
          v[i + 30 * (j + 30 * k)] = 3;
          ++count;
        }
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY()).toRotationMatrix();
  auto world = [&](const Eigen::Vector3d& ijk) -> Eigen::Vector3d { return R * (1.5 * ijk) + Eigen::Vector3d(100, 0, 0); };
  LabelSurfaceOptions o;
  o.target_triangles = 3000;
  const TriMesh m = SurfaceFromLabels(v, size, {3}, world, o);
  RepairReport rep;
  const TriMesh fixed = RepairSurface(m, "labels", {}, &rep);
  const double voxel_volume = count * 1.5 * 1.5 * 1.5;
  EXPECT_NEAR(AnalyzeMesh(fixed).signed_volume / voxel_volume, 1.0, 0.03);
  EXPECT_LE(fixed.num_faces(), 3300);
  const Eigen::Vector3d centre = fixed.V.colwise().mean();
  EXPECT_LT((centre - world(Eigen::Vector3d::Constant(14.5))).norm(), 0.3);
  EXPECT_THROW(SurfaceFromLabels(v, size, {9}, world, o), base::InputError);
}

}  // namespace
}  // namespace resectar::geometry
