#include <cmath>

#include <Eigen/Geometry>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/process.h"
#include "core/geometry/shapes.h"
#include "core/io/case_manifest.h"
#include "core/io/label_volume.h"
#include "core/io/mesh_io.h"
#include "core/io/tet_mesh_io.h"
#include "core/prep/prepare.h"
#include "tests/test_util.h"

namespace resectar::prep {
namespace {

using test::TempDir;
namespace fs = std::filesystem;

io::CaseManifest SurfaceCase(const fs::path& dir, double scale = 1.0,
                             const Eigen::Vector3d& tumour_centre = {18.0, 16.0, 4.0}) {
  geometry::TriMesh organ = geometry::MakeKidneyBean({55.0, 30.0, 22.5}, 4);
  organ.V *= scale;
  io::WriteMesh(dir / "preop" / "organ.stl", organ, io::Space::kRAS);
  io::WriteMesh(dir / "preop" / "t1.stl", geometry::MakeIcosphere(3, 4.0 * scale, tumour_centre * scale),
                io::Space::kRAS);
  io::CaseManifest m;
  m.name = "test";
  m.preop_space = "RAS";
  m.organ = "preop/organ.stl";
  m.tumours.push_back({"T1", "preop/t1.stl", 5.0});
  m.calibration = "calibration/camera.yml";
  io::SaveCase(dir, m);
  return m;
}

TEST(Prepare, SurfacesGiveACompleteModelPackage) {
  TempDir dir;
  SurfaceCase(dir.path());
  const PrepareResult r = RunPrepare(dir.path(), {});
  ASSERT_TRUE(r.ok) << r.message;
  for (const char* f : {"model/model.json", "model/fem.vtu", "model/organ.vtp", "model/tumour_01.vtp",
                        "model/margin_01.vtp"}) {
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  }
  EXPECT_FALSE(fs::exists(dir / ".model.partial"));
  // The tumour: a sphere of 4 mm (0.268 ml); its 5 mm margin: a sphere of 9 mm (3.054 ml).
  EXPECT_NEAR(r.metrics["tumour_volume_ml"].get<double>(), 0.268, 0.268 * 0.01);
  EXPECT_NEAR(r.metrics["margin_volume_ml"].get<double>(), 3.054, 3.054 * 0.02);
  const io::TetMeshFile fem = io::ReadTetMesh(dir / "model" / "fem.vtu");
  EXPECT_EQ(fem.mesh.T.rows(), r.metrics["tets"].get<int>());
  // Tets overlapping the tumour are stiffer: a blend between 7 and 532 kPa.
  const Eigen::VectorXd young = fem.mesh.cell_data.at("young_modulus").col(0);
  EXPECT_DOUBLE_EQ(young.minCoeff(), 7.0);
  EXPECT_GT(young.maxCoeff(), 100.0);
  EXPECT_LE(young.maxCoeff(), 532.0);
  // 6 mm grid cells: volume covers the organ (150.9 ml) and not much more than a cell layer.
  const double fem_ml = r.metrics["fem_volume_ml"].get<double>();
  EXPECT_GT(fem_ml, r.metrics["organ_volume_ml"].get<double>());
  EXPECT_LT(fem_ml, 2.0 * r.metrics["organ_volume_ml"].get<double>());
  EXPECT_EQ(r.metrics["organ_vertices_extrapolated"].get<int>(), 0);
  EXPECT_EQ(r.metrics["tumour_vertices_extrapolated"].get<int>(), 0);
  const auto organ = io::ReadMesh(dir / "model" / "organ.vtp");
  EXPECT_TRUE(geometry::AnalyzeMesh(organ.mesh).closed);
  EXPECT_EQ(organ.declared_space, io::Space::kRAS);
}

TEST(Prepare, LabelVolumeGivesSurfacesInWorldCoordinates) {
  TempDir dir;
  // An ellipsoidal organ (label 1) holding a ball tumour (label 2), rotated and anisotropic.
  io::LabelVolume v;
  v.size = {70, 50, 30};
  v.spacing = {1.0, 1.2, 2.0};
  v.origin = {-30, 20, 5};
  v.direction = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  v.space = io::Space::kRAS;
  v.labels.assign(v.num_voxels(), 0);
  const Eigen::Vector3d centre(35 * 1.0, 25 * 1.2, 15 * 2.0), tumour(45 * 1.0, 25 * 1.2, 15 * 2.0);
  int tumour_voxels = 0;
  for (int k = 0; k < 30; ++k)
    for (int j = 0; j < 50; ++j)
      for (int i = 0; i < 70; ++i) {
        const Eigen::Vector3d p(i * 1.0, j * 1.2, k * 2.0);
        const Eigen::Vector3d q = (p - centre).cwiseQuotient(Eigen::Vector3d(30, 24, 22));
        auto& l = v.labels[i + 70 * (j + 50 * k)];
        if (q.norm() < 1.0) l = 1;
        if ((p - tumour).norm() < 6.0) {
          l = 2;
          ++tumour_voxels;
        }
      }
  io::WriteLabelVolume(dir / "preop" / "labels.nii.gz", v);
  io::CaseManifest m;
  m.preop_space = "RAS";
  m.label_volume = "preop/labels.nii.gz";
  m.labels[1] = {"organ", "kidney"};
  m.labels[2] = {"tumour", "T1"};
  m.tumours.push_back({"T1", "", 4.0});
  m.calibration = "calibration/camera.yml";
  io::SaveCase(dir.path(), m);
  const PrepareResult r = RunPrepare(dir.path(), {});
  ASSERT_TRUE(r.ok);
  const double voxel_ml = tumour_voxels * 1.0 * 1.2 * 2.0 / 1000.0;
  EXPECT_NEAR(r.metrics["tumour_volume_ml"].get<double>() / voxel_ml, 1.0, 0.05);
  // The tumour's centroid in world coordinates: origin + R · (spacing ⊙ index).
  const auto t = io::ReadMesh(dir / "model" / "tumour_01.vtp").mesh;
  const Eigen::Vector3d expected = v.origin + v.direction * tumour;
  EXPECT_LT((Eigen::Vector3d(t.V.colwise().mean()) - expected).norm(), 0.5);
  // Organ volume: the ellipsoid, 4/3 π 30·24·22 mm³ = 66.35 ml (voxelised: within 3 %).
  EXPECT_NEAR(r.metrics["organ_volume_ml"].get<double>() / 66.35, 1.0, 0.03);
}

TEST(Prepare, OpenHelpKidneyWithItsExophyticTumour) {
  RESECTAR_REQUIRE_SHARED(data, "openhelp-kidney");
  TempDir dir;
  fs::create_directories(dir / "preop");
  fs::copy(data / "kidney.stl", dir / "preop" / "kidney.stl");
  fs::copy(data / "tumor.stl", dir / "preop" / "tumor.stl");
  io::CaseManifest m;
  m.preop_space = "RAS";
  m.organ = "preop/kidney.stl";
  m.tumours.push_back({"T1", "preop/tumor.stl", 5.0});
  m.calibration = "calibration/camera.yml";
  io::SaveCase(dir.path(), m);
  const PrepareResult r = RunPrepare(dir.path(), {});
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.metrics["exophytic_tumours"].get<int>(), 1);
  EXPECT_NEAR(r.metrics["organ_volume_ml"].get<double>(), 153.4, 0.5);
  // The grid keeps the cells touching the exophytic part too: no tumour vertex extrapolated.
  EXPECT_EQ(r.metrics["tumour_vertices_extrapolated"].get<int>(), 0);
  EXPECT_GT(r.metrics["tets"].get<int>(), 3000);
}

TEST(Prepare, TetgenMesherGivesAConformingModel) {
  if (base::FindProgram("tetgen").empty()) GTEST_SKIP() << "tetgen is not installed";
  TempDir dir;
  SurfaceCase(dir.path());
  PrepareOptions o;
  o.mesher = prep::Mesher::kTetgen;
  const PrepareResult r = RunPrepare(dir.path(), o);
  ASSERT_TRUE(r.ok);
  // A conforming mesh fills the organ itself (within the decimation's error).
  EXPECT_NEAR(r.metrics["fem_volume_ml"].get<double>() / r.metrics["organ_volume_ml"].get<double>(), 1.0, 0.02);
  EXPECT_GT(r.metrics["quality_min"].get<double>(), 0.0);
}

void ExpectPrepareFails(const fs::path& dir, const std::string& phrase) {
  const std::string before = fs::exists(dir / "model" / "model.json")
                                 ? base::ReadFileBytes(dir / "model" / "model.json") : "";
  try {
    RunPrepare(dir, {});
    ADD_FAILURE() << "no error, expected: " << phrase;
  } catch (const base::Error& e) {
    EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
  }
  // Nothing lost: an earlier package stays as it was; no partial package is left.
  const std::string after = fs::exists(dir / "model" / "model.json")
                                ? base::ReadFileBytes(dir / "model" / "model.json") : "";
  EXPECT_EQ(before, after);
  EXPECT_FALSE(fs::exists(dir / ".model.partial"));
}

TEST(Prepare, BadInputsGiveClearErrorsAndKeepThePreviousModel) {
  TempDir dir;
  SurfaceCase(dir.path());
  ASSERT_TRUE(RunPrepare(dir.path(), {}).ok);
  // Organ in metres.
  TempDir metres;
  SurfaceCase(metres.path(), 0.001);
  ExpectPrepareFails(metres.path(), "metres");
  // Tumour outside the organ.
  TempDir outside;
  SurfaceCase(outside.path(), 1.0, {0, 0, 60});
  ExpectPrepareFails(outside.path(), "outside the organ");
  // A truncated organ file replaces the good one: the earlier model stays.
  const std::string good = base::ReadFileBytes(dir / "preop" / "organ.stl");
  base::WriteFileAtomic(dir / "preop" / "organ.stl", good.substr(0, good.size() / 2));
  ExpectPrepareFails(dir.path(), "truncated");
  // A self-intersecting organ.
  geometry::TriMesh dented = geometry::MakeKidneyBean({55.0, 30.0, 22.5}, 3);
  int top = 0;
  dented.V.col(2).maxCoeff(&top);
  dented.V(top, 2) = -40.0;
  io::WriteMesh(dir / "preop" / "organ.stl", dented, io::Space::kRAS);
  ExpectPrepareFails(dir.path(), "intersects itself");
}

// Every broken surface of the foundation's corpus, used as the organ, gets its clear error.
TEST(Prepare, CorpusSurfacesAreRefusedWithTheirReason) {
  const fs::path corpus = fs::path(RESECTAR_TEST_DATA_DIR) / "bad";
  int tried = 0;
  for (const auto& e : fs::directory_iterator(corpus)) {
    const std::string ext = base::LowerExtension(e.path());
    if (!io::IsMeshExtension(ext) || e.path().filename() == "empty_cloud.ply") continue;
    TempDir dir;
    SurfaceCase(dir.path());
    const std::string organ = "preop/broken_organ." + ext;
    fs::copy_file(e.path(), dir / organ);
    io::CaseManifest m = io::LoadCase(dir.path());
    m.organ = organ;
    io::SaveCase(dir.path(), m);
    try {
      RunPrepare(dir.path(), {});
      ADD_FAILURE() << e.path().filename() << ": accepted";
    } catch (const base::Error& err) {
      EXPECT_NE(std::string(err.what()).find("broken_organ." + ext), std::string::npos) << err.what();
    }
    EXPECT_FALSE(fs::exists(dir / "model"));
    ++tried;
  }
  EXPECT_GT(tried, 15);
}

}  // namespace
}  // namespace resectar::prep
