// `new-case` (issue 15): a case from files alone — surfaces or a label volume, a calibration,
// videos and ports — checked before anything is written; bad input gets a message naming the
// file and the problem, and no case.
#include <fstream>

#include <gtest/gtest.h>

#include "core/base/file_util.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/io/mesh_io.h"
#include "core/pipeline/new_case.h"
#include "core/pipeline/stages.h"
#include "tests/test_util.h"

namespace resectar::pipeline {
namespace {

using test::TempDir;

// A small phantom with videos and a label map: the "user's files" (analytic: seconds).
const fs::path& Source() {
  static TempDir dir;
  static const fs::path c = [] {
    phantom::PhantomOptions o;
    o.deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
    o.width = 320;
    o.height = 180;
    o.exploration_s = 3;
    o.live_s = 2;
    o.fps = 10;
    o.label_volume = true;
    const StageResult r = RunPhantom(dir / "p", o);
    EXPECT_TRUE(r.ok()) << r.message;
    return dir / "p";
  }();
  return c;
}

NewCaseOptions FromSurfaces(const fs::path& out) {
  NewCaseOptions o;
  o.out = out.string();
  o.organ = (Source() / "preop" / "organ.stl").string();
  o.tumours = {(Source() / "preop" / "tumour_01.stl").string(), (Source() / "preop" / "tumour_02.stl").string()};
  o.calibration = (Source() / "calibration" / "camera.yml").string();
  o.exploration = (Source() / "video" / "exploration.avi").string();
  o.live = (Source() / "video" / "live.avi").string();
  o.ports = (Source() / "ports.json").string();
  return o;
}

TEST(NewCase, FromSurfacesCopiesEveryFileAndPrepares) {
  TempDir dir;
  const StageResult r = RunNewCase(FromSurfaces(dir / "mine"));
  ASSERT_TRUE(r.ok()) << r.message;
  const io::CaseManifest m = io::LoadCase(dir / "mine");
  ASSERT_EQ(m.tumours.size(), 2u);
  EXPECT_EQ(m.tumours[1].surface, "preop/tumour_02.stl");
  EXPECT_EQ(m.preop_space, "RAS");  // the phantom's STL header declares it
  EXPECT_EQ(base::ReadFileBytes(dir / "mine" / m.exploration_video), base::ReadFileBytes(Source() / "video" / "exploration.avi"));
  EXPECT_EQ(base::ReadFileBytes(dir / "mine" / "ports.json"), base::ReadFileBytes(Source() / "ports.json"));
  EXPECT_FALSE(fs::is_symlink(dir / "mine" / m.organ));
  EXPECT_TRUE(io::Describe(dir / "mine").ok());
  EXPECT_TRUE(fs::exists(dir / "mine" / "reports" / "new-case.json"));
  const StageResult prepared = RunPrepare(dir / "mine", {});
  EXPECT_TRUE(prepared.ok()) << prepared.message;
}

TEST(NewCase, FromALabelVolumeWithLinks) {
  TempDir dir;
  NewCaseOptions o = FromSurfaces(dir / "mine");
  o.organ.clear();
  o.tumours.clear();
  o.label_volume = (Source() / "preop" / "labels.nii.gz").string();
  o.labels = "organ=1,tumour=2,tumour=3";
  o.live.clear();
  o.camera = 0;
  o.link = true;
  const StageResult r = RunNewCase(o);
  ASSERT_TRUE(r.ok()) << r.message;
  const io::CaseManifest m = io::LoadCase(dir / "mine");
  EXPECT_EQ(m.label_volume, "preop/labels.nii.gz");
  ASSERT_EQ(m.tumours.size(), 2u);
  EXPECT_EQ(m.labels.at(3).role, "tumour");
  EXPECT_EQ(m.extra.value("live_camera", -1), 0);
  EXPECT_TRUE(m.live_video.empty());
  EXPECT_TRUE(fs::is_symlink(dir / "mine" / m.label_volume));
  EXPECT_EQ(fs::read_symlink(dir / "mine" / m.label_volume), fs::absolute(o.label_volume).lexically_normal());
}

TEST(NewCase, TheSharedDataOrganWithAPhantomsVideos) {
  RESECTAR_REQUIRE_SHARED(openhelp, "openhelp-kidney");
  TempDir dir;
  NewCaseOptions o = FromSurfaces(dir / "openhelp");
  o.organ = (openhelp / "kidney.stl").string();
  o.tumours = {(openhelp / "tumor.stl").string()};
  o.space = "RAS";  // from 3D Slicer (the data's README)
  const StageResult r = RunNewCase(o);
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(io::LoadCase(dir / "openhelp").preop_space, "RAS");
  EXPECT_TRUE(RunPrepare(dir / "openhelp", {}).ok());
}

// Every refusal names the file and the problem, and leaves no case (nor a staging folder).
void ExpectRefused(const NewCaseOptions& o, const std::string& file, const std::string& why) {
  SCOPED_TRACE(file + ": " + why);
  const StageResult r = RunNewCase(o);
  EXPECT_FALSE(r.ok());
  EXPECT_NE(r.message.find(file), std::string::npos) << r.message;
  EXPECT_NE(r.message.find(why), std::string::npos) << r.message;
  const fs::path out(o.out);
  EXPECT_FALSE(fs::exists(out / "case.json")) << r.message;
  for (const auto& e : fs::directory_iterator(out.parent_path())) {
    EXPECT_EQ(e.path().filename().string().find(".resectar"), std::string::npos) << e.path();
  }
}

TEST(NewCase, RefusesBadInputByName) {
  TempDir dir;
  const fs::path out = dir / "new";
  // A mesh in metres.
  io::MeshFile organ = io::ReadMesh(Source() / "preop" / "organ.stl");
  organ.mesh.V *= 0.001;
  io::WriteMesh(dir / "organ_m.stl", organ.mesh);
  NewCaseOptions o = FromSurfaces(out);
  o.organ = (dir / "organ_m.stl").string();
  ExpectRefused(o, "organ_m.stl", "metres");
  // A tumour larger than the organ (the organ in mm, the tumour in something else).
  io::MeshFile tumour = io::ReadMesh(Source() / "preop" / "tumour_01.stl");
  tumour.mesh.V *= 25.0;
  io::WriteMesh(dir / "big_tumour.stl", tumour.mesh);
  o = FromSurfaces(out);
  o.tumours = {(dir / "big_tumour.stl").string()};
  ExpectRefused(o, "big_tumour.stl", "larger than the organ");
  // A calibration of another image size.
  std::string cal = base::ReadFileBytes(Source() / "calibration" / "camera.yml");
  const auto at = cal.find("image_width: 320");
  ASSERT_NE(at, std::string::npos);
  cal.replace(at, 16, "image_width: 640");
  std::ofstream(dir / "other.yml") << cal;
  o = FromSurfaces(out);
  o.calibration = (dir / "other.yml").string();
  ExpectRefused(o, "exploration.avi", "the calibration other.yml is for 640×180 px");
  // A video that will not open.
  std::ofstream(dir / "broken.avi") << "not a video at all";
  o = FromSurfaces(out);
  o.live = (dir / "broken.avi").string();
  ExpectRefused(o, "broken.avi", "cannot be opened as a video");
  // A missing file.
  o = FromSurfaces(out);
  o.tumours.push_back((dir / "nowhere.stl").string());
  ExpectRefused(o, "nowhere.stl", "not found");
  // A declared space that contradicts --space.
  o = FromSurfaces(out);
  o.space = "LPS";
  ExpectRefused(o, "organ.stl", "declares the RAS frame, but --space says LPS");
  // A label the volume does not hold.
  o = FromSurfaces(out);
  o.organ.clear();
  o.tumours.clear();
  o.label_volume = (Source() / "preop" / "labels.nii.gz").string();
  o.labels = "organ=1,tumour=7";
  ExpectRefused(o, "labels.nii.gz", "no voxel of label 7");
  o.labels = "organ=1,tumor=2";
  ExpectRefused(o, "--labels", "\"tumor=2\" is not ROLE=VALUE");
  // A folder that holds something is never touched.
  fs::create_directories(out);
  std::ofstream(out / "keep.txt") << "mine";
  const StageResult r = RunNewCase(FromSurfaces(out));
  EXPECT_FALSE(r.ok());
  EXPECT_NE(r.message.find("is not an empty folder"), std::string::npos) << r.message;
  EXPECT_EQ(base::ReadFileBytes(out / "keep.txt"), "mine");
}

}  // namespace
}  // namespace resectar::pipeline
