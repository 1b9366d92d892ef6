#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/geometry/shapes.h"
#include "core/io/mesh_io.h"
#include "core/io/ply.h"
#include "core/io/point_cloud.h"
#include "tests/test_util.h"

namespace resectar::io {
namespace {

using geometry::TriMesh;
using test::TempDir;

TriMesh Sphere() { return geometry::MakeIcosphere(2, 20.0, {1.0, -2.0, 3.0}); }

// Same triangles (up to vertex numbering), float precision.
void ExpectSameSurface(const TriMesh& a, const TriMesh& b, double tol) {
  ASSERT_EQ(a.num_faces(), b.num_faces());
  ASSERT_EQ(a.num_vertices(), b.num_vertices());
  for (int f = 0; f < a.num_faces(); ++f) {
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR((a.V.row(a.F(f, k)) - b.V.row(b.F(f, k))).norm(), 0.0, tol) << "face " << f;
    }
  }
}

class MeshRoundTrip : public ::testing::TestWithParam<std::string> {};

TEST_P(MeshRoundTrip, WritesAndReadsTheSameSurface) {
  TempDir dir;
  const TriMesh m = Sphere();
  const auto path = dir / ("mesh." + GetParam());
  WriteMesh(path, m, Space::kLPS);
  const MeshFile f = ReadMesh(path);
  // STL stores float32; the others keep doubles (OBJ with 17 digits).
  ExpectSameSurface(m, f.mesh, GetParam() == "stl" ? 1e-5 : 1e-9);
  if (GetParam() != "obj") {
    EXPECT_EQ(f.declared_space, Space::kLPS) << GetParam();
  }
}
INSTANTIATE_TEST_SUITE_P(Formats, MeshRoundTrip, ::testing::Values("stl", "ply", "obj", "vtp"));

TEST(MeshIo, AsciiStlIsReadAndWelded) {
  const std::string stl =
      "solid t\n"
      " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n"
      "  endloop\n endfacet\n"
      " facet normal 0 0 1\n  outer loop\n   vertex 1 0 0\n   vertex 1 1 0\n   vertex 0 1 0\n"
      "  endloop\n endfacet\n"
      "endsolid t\n";
  Space space;
  std::string format;
  const TriMesh m = ParseStl(stl, "t.stl", &space, &format);
  EXPECT_EQ(format, "stl-ascii");
  EXPECT_EQ(m.num_faces(), 2);
  EXPECT_EQ(m.num_vertices(), 4);  // shared corners merged
}

TEST(MeshIo, BinaryStlStartingWithSolidIsBinary) {
  // Many exporters start the binary header with "solid"; the size rule decides.
  std::string stl = SerializeStl(Sphere(), Space::kRAS);
  std::memcpy(stl.data(), "solid binary", 12);
  Space space;
  std::string format;
  const TriMesh m = ParseStl(stl, "b.stl", &space, &format);
  EXPECT_EQ(format, "stl-binary");
  EXPECT_EQ(m.num_faces(), Sphere().num_faces());
}

TEST(MeshIo, SpaceConversionNegatesXY) {
  TempDir dir;
  const TriMesh m = Sphere();
  WriteMesh(dir / "ras.stl", m, Space::kRAS);
  MeshReadOptions o;
  o.convert_to = Space::kLPS;
  const MeshFile f = ReadMesh(dir / "ras.stl", o);
  EXPECT_EQ(f.space, Space::kLPS);
  // STL welding renumbers vertices: compare the centroids (1, -2, 3) -> (-1, 2, 3).
  const Eigen::Vector3d c = f.mesh.V.colwise().mean();
  EXPECT_NEAR(c.x(), -1.0, 1e-4);
  EXPECT_NEAR(c.y(), 2.0, 1e-4);
  EXPECT_NEAR(c.z(), 3.0, 1e-4);
  // A file that says nothing cannot be converted unless the user says what it is.
  WriteMesh(dir / "plain.obj", m);
  EXPECT_THROW(ReadMesh(dir / "plain.obj", o), base::InputError);
  o.assume_space = Space::kRAS;
  EXPECT_EQ(ReadMesh(dir / "plain.obj", o).space, Space::kLPS);
}

TEST(MeshIo, LegacyVtkPolyData) {
  const std::string vtk =
      "# vtk DataFile Version 3.0\nSPACE=RAS tetra\nASCII\nDATASET POLYDATA\n"
      "POINTS 4 float\n0 0 0 1 0 0 0 1 0 0 0 1\n"
      "POLYGONS 4 16\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
  const MeshFile f = ParseMesh(vtk, "t.vtk", "vtk");
  EXPECT_EQ(f.mesh.num_faces(), 4);
  EXPECT_EQ(f.declared_space, Space::kRAS);
}

TEST(MeshIo, PlyQuadsAreSplitAndBigEndianWorks) {
  // A unit square as one quad, big-endian binary.
  std::string ply =
      "ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\n"
      "property float y\nproperty float z\nelement face 1\n"
      "property list uchar int vertex_indices\nend_header\n";
  auto be_float = [&](float v) {
    unsigned char b[4];
    std::memcpy(b, &v, 4);
    for (int i = 3; i >= 0; --i) ply.push_back(static_cast<char>(b[i]));
  };
  auto be_int = [&](int v) {
    for (int i = 3; i >= 0; --i) ply.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  };
  const float xy[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  for (auto& p : xy) {
    be_float(p[0]);
    be_float(p[1]);
    be_float(0);
  }
  ply.push_back(4);
  for (int i = 0; i < 4; ++i) be_int(i);
  const PlyData d = ParsePly(ply, "q.ply");
  EXPECT_EQ(d.faces.rows(), 2);
  EXPECT_FLOAT_EQ(static_cast<float>(d.vertices(2, 0)), 1.0f);
  EXPECT_FLOAT_EQ(static_cast<float>(d.vertices(2, 1)), 1.0f);
}

struct BadMesh {
  const char* name;
  const char* ext;
  std::string bytes;
  const char* expected;  // a phrase the message must contain
};

std::string TruncatedStl() {
  std::string s = SerializeStl(Sphere(), Space::kUnknown);
  return s.substr(0, s.size() - 30);
}
std::string NanStl() {
  TriMesh m = Sphere();
  m.V(3, 1) = std::nan("");
  return SerializeStl(m, Space::kUnknown);
}

TEST(MeshIo, MalformedFilesGiveClearErrors) {
  const std::vector<BadMesh> cases = {
      {"empty", "stl", "", "empty"},
      {"truncated binary stl", "stl", TruncatedStl(), "truncated"},
      {"nan stl", "stl", NanStl(), "non-finite"},
      {"short stl", "stl", std::string(40, '\x01'), "too short"},
      {"ascii stl without end", "stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n",
       "truncated"},
      {"ply vertex count too large", "ply",
       "ply\nformat binary_little_endian 1.0\nelement vertex 100000\nproperty float x\n"
       "property float y\nproperty float z\nend_header\n" + std::string(24, '\0'),
       "too short"},
      {"ply face index out of range", "ply",
       "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
       "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
       "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
       "refers to vertex"},
      {"ply nan", "ply",
       "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
       "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
       "0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n",
       "non-finite"},
      {"ply without end_header", "ply", "ply\nformat ascii 1.0\nelement vertex 3\n", "end_header"},
      {"garbage ply", "ply", std::string("\x89PNG\r\n\x1a\n garbage", 17), "not a PLY"},
      {"obj bad index", "obj", "v 0 0 0\nv 1 0 0\nf 1 2 9\n", "not defined"},
      {"obj inf", "obj", "v 0 0 inf\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"},
      {"obj binary", "obj", std::string("\0\0\0\x01\x02", 5), "not a text"},
      {"obj no faces", "obj", "v 0 0 0\n", "no triangles"},
      {"vtp garbage", "vtp", "<VTKFile type=\"PolyData\"><oops", "VTK"},
  };
  for (const auto& c : cases) {
    try {
      ParseMesh(c.bytes, "bad." + std::string(c.ext), c.ext);
      ADD_FAILURE() << c.name << ": no error";
    } catch (const base::Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find("bad." + std::string(c.ext)), std::string::npos) << c.name << ": " << msg;
      EXPECT_NE(msg.find(c.expected), std::string::npos) << c.name << ": " << msg;
      EXPECT_EQ(msg.find('\n'), std::string::npos) << c.name << ": one line: " << msg;
    }
  }
}

TEST(PointCloud, RoundTripWithNormalsAndColours) {
  TempDir dir;
  PointCloud c;
  c.points = Eigen::MatrixX3d::Random(50, 3) * 40.0;
  c.normals = Eigen::MatrixX3d::Random(50, 3).rowwise().normalized();
  c.colors = Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 3>::Constant(50, 3, 7);
  c.colors(3, 1) = 250;
  WritePointCloud(dir / "c.ply", c);
  const PointCloud back = ReadPointCloud(dir / "c.ply");
  ASSERT_EQ(back.size(), 50);
  EXPECT_TRUE(back.points.isApprox(c.points, 1e-12));
  EXPECT_TRUE(back.normals.isApprox(c.normals, 1e-6));
  EXPECT_EQ(back.colors(3, 1), 250);
  // An empty cloud is refused with the file named.
  PlyData empty;
  test::WriteBytes(dir / "empty.ply", SerializePly(empty));
  try {
    ReadPointCloud(dir / "empty.ply");
    FAIL();
  } catch (const base::FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("empty.ply"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("empty"), std::string::npos);
  }
}

TEST(SharedData, OpenHelpKidneyIsAClosedRasSurface) {
  RESECTAR_REQUIRE_SHARED(dir, "openhelp-kidney");
  const MeshFile f = ReadMesh(dir / "kidney.stl");
  EXPECT_EQ(f.format, "stl-binary");
  EXPECT_EQ(f.declared_space, Space::kRAS);
  const auto s = geometry::AnalyzeMesh(f.mesh);
  EXPECT_TRUE(s.closed);
  EXPECT_TRUE(s.oriented);
  EXPECT_GT(s.signed_volume, 0.0);
  // A real kidney: about 6 × 6 × 10 cm.
  EXPECT_NEAR(s.extent().maxCoeff(), 101.6, 1.0);
}

TEST(SharedData, SofaLiverObjAndVtk) {
  RESECTAR_REQUIRE_SHARED(dir, "sofa-liver");
  const MeshFile obj = ReadMesh(dir / "surface" / "liver-smoothUV.obj");
  EXPECT_EQ(obj.mesh.num_faces(), 4384);
  EXPECT_TRUE(geometry::AnalyzeMesh(obj.mesh).closed);
  const MeshFile vtk = ReadMesh(dir / "surface" / "liver.vtk");
  EXPECT_EQ(vtk.format, "vtk-legacy");
  EXPECT_EQ(vtk.mesh.num_faces(), 10000);
}

}  // namespace
}  // namespace resectar::io
