// `new-case` (issue 15): a case from files alone — surfaces or a label volume, a calibration,
// videos and ports — checked before anything is written; bad input gets a message naming the
// file and the problem, and no case.
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/file_util.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/io/mesh_io.h"
#include "core/pipeline/calibrate_stage.h"
#include "core/pipeline/new_case.h"
#include "core/pipeline/stages.h"
#include "core/pipeline/stereo_stage.h"
#include "core/track/roi_case.h"
#include "core/track/safety_case.h"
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

// A stereo case from real data (issue 19: "the three commands work … on the shared stereo
// frames"): the Hamlyn heart phantom's frame 100 moved across the image by a known sub-pixel
// path (the same shift in both eyes keeps its disparity, so the heart keeps its depth), written
// as the two eyes' live videos and as one side-by-side video; its calibration imported from the
// SciKit-Surgery text files. roi-track, safety-volume and stereo run on it.
void ExpectRefused(const NewCaseOptions& o, const std::string& file, const std::string& why);

Eigen::Vector2d HamlynShift(int k) { return {6.0 * std::sin(0.21 * k), 4.0 * std::sin(0.13 * k + 0.5)}; }

void WriteShiftedVideos(const cv::Mat& left, const cv::Mat& right, int frames, const fs::path& dir) {
  const int fourcc = cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
  cv::VideoWriter l((dir / "left.avi").string(), fourcc, 25, left.size());
  cv::VideoWriter r((dir / "right.avi").string(), fourcc, 25, left.size());
  cv::VideoWriter both((dir / "sbs.avi").string(), fourcc, 25, cv::Size(2 * left.cols, left.rows));
  ASSERT_TRUE(l.isOpened() && r.isOpened() && both.isOpened());
  for (int k = 0; k < frames; ++k) {
    const Eigen::Vector2d t = HamlynShift(k);
    const cv::Mat A = (cv::Mat_<double>(2, 3) << 1, 0, t.x(), 0, 1, t.y());
    cv::Mat wl, wr, sbs;
    cv::warpAffine(left, wl, A, left.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
    cv::warpAffine(right, wr, A, right.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
    cv::hconcat(wl, wr, sbs);
    l.write(wl);
    r.write(wr);
    both.write(sbs);
  }
}

TEST(SharedData, HamlynHeartAsAStereoCase) {
  RESECTAR_REQUIRE_SHARED(hamlyn, "hamlyn-heart-stereo");
  TempDir dir;
  const cv::Mat left = cv::imread((hamlyn / "f7_dynamic_deint_L_0100.png").string(), cv::IMREAD_COLOR);
  const cv::Mat right = cv::imread((hamlyn / "f7_dynamic_deint_R_0100.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(left.empty());
  ASSERT_FALSE(right.empty());
  constexpr int kFrames = 40;
  WriteShiftedVideos(left, right, kFrames, dir.path());

  CalibrateOptions c;
  c.import_from = hamlyn.string();
  c.image_size = "360x288";
  c.out = (dir / "hamlyn.yml").string();
  const StageResult imported = RunCalibrate(c);
  ASSERT_TRUE(imported.ok()) << imported.message;

  // Two cases: the eyes as two files, and one side-by-side video.
  NewCaseOptions o = FromSurfaces(dir / "two_files");
  o.calibration = c.out;
  o.exploration = (dir / "left.avi").string();
  o.exploration_right = (dir / "right.avi").string();
  o.live = (dir / "left.avi").string();
  o.live_right = (dir / "right.avi").string();
  o.ports.clear();
  StageResult made = RunNewCase(o);
  ASSERT_TRUE(made.ok()) << made.message;
  const io::CaseManifest m = io::LoadCase(dir / "two_files");
  EXPECT_EQ(m.live_video_right, "video/live_right.avi");
  EXPECT_EQ(m.exploration_video_right, "video/exploration_right.avi");
  NewCaseOptions sbs = o;
  sbs.out = (dir / "side_by_side").string();
  sbs.exploration = sbs.live = (dir / "sbs.avi").string();
  sbs.exploration_right.clear();
  sbs.live_right.clear();
  made = RunNewCase(sbs);
  ASSERT_TRUE(made.ok()) << made.message;
  // A right eye beside a side-by-side left is refused by name, and so is a mono calibration's.
  NewCaseOptions bad = sbs;
  bad.out = (dir / "bad").string();
  bad.live_right = (dir / "right.avi").string();
  ExpectRefused(bad, "right.avi", "side by side");
  bad = FromSurfaces(dir / "bad");
  bad.live_right = (Source() / "video" / "live.avi").string();
  ExpectRefused(bad, "live.avi", "needs a stereo calibration");

  // roi-track at the middle of the heart's mask (its disc is centred near (199, 203)).
  track::RoiCaseOptions ro;
  ro.point = "199,203";
  ro.write_video = false;
  std::vector<track::RoiTrackRow> rows[2];
  for (int variant = 0; variant < 2; ++variant) {
    const fs::path case_dir = dir / (variant == 0 ? "two_files" : "side_by_side");
    const StageResult r = pipeline::RunRoiTrack(case_dir, ro);
    ASSERT_TRUE(r.ok()) << r.message;
    rows[variant] = track::ReadRoiTrack(case_dir / "roi" / "track.csv");
    ASSERT_EQ(rows[variant].size(), static_cast<std::size_t>(kFrames)) << case_dir;
  }
  // The clicked point follows the known shift (MJPEG and the heart's highlights, which do not
  // move with a shifted image in reality but do here, are the only disturbances): ≤ 0.3 px
  // median, ≤ 1 px worst; its depth stays put (the disparity did not change): ≤ 0.5 mm spread.
  std::vector<double> err, z;
  int valid = 0;
  for (const track::RoiTrackRow& row : rows[0]) {
    const Eigen::Vector2d truth = Eigen::Vector2d(199, 203) + HamlynShift(row.frame) - HamlynShift(0);  // clicked in frame 0
    err.push_back((row.poi_left_px - truth).norm());
    if (row.poi_valid) ++valid, z.push_back(row.poi_mm.z());
  }
  std::sort(err.begin(), err.end());
  std::sort(z.begin(), z.end());
  ASSERT_GE(valid, kFrames - 2);
  const double z_spread = z[z.size() * 95 / 100] - z[z.size() * 5 / 100];
  std::cout << "[hamlyn roi-track] POI px error median " << err[err.size() / 2] << ", max " << err.back() << "; depth "
            << z[z.size() / 2] << " mm, 5-95 % spread " << z_spread << " mm, " << valid << "/" << kFrames << " valid\n";
  EXPECT_LE(err[err.size() / 2], 0.3);
  EXPECT_LE(err.back(), 1.0);
  EXPECT_LE(z_spread, 0.5);
  EXPECT_GT(z[z.size() / 2], 30.0);  // a heart phantom some 4–9 cm from the scope
  EXPECT_LT(z[z.size() / 2], 120.0);
  // The side-by-side video gives the same track (its own MJPEG blocks): ≤ 0.3 px.
  for (int k = 0; k < kFrames; ++k)
    EXPECT_LE((rows[1][k].poi_left_px - rows[0][k].poi_left_px).norm(), 0.3) << "frame " << k;

  // safety-volume on an area of 30 px radius around the same point, repeatable.
  track::SafetyArea area;
  for (int i = 0; i < 12; ++i)
    area.polygon.push_back(Eigen::Vector2d(199 + 30 * std::cos(i * M_PI / 6), 203 + 30 * std::sin(i * M_PI / 6)));
  std::ofstream(dir / "area.json") << track::SafetyAreaJson(area);
  track::SafetyCaseOptions so;
  so.area = (dir / "area.json").string();
  so.reconstruct_every = 1;
  so.realtime = false;
  so.write_video = false;
  const StageResult safety = pipeline::RunSafetyVolume(dir / "two_files", so);
  ASSERT_TRUE(safety.ok()) << safety.message;
  const std::vector<track::SafetyTrackRow> track = track::ReadSafetyTrack(dir / "two_files" / "safety" / "track.csv");
  ASSERT_EQ(track.size(), static_cast<std::size_t>(kFrames));
  int shown = 0;
  std::vector<double> polygon_err, centre_z;
  for (const track::SafetyTrackRow& row : track) {
    if (row.volume_frame >= 0) ++shown, centre_z.push_back(row.centre.z());
    ASSERT_EQ(row.polygon.size(), area.polygon.size()) << "frame " << row.frame;
    for (std::size_t i = 0; i < area.polygon.size(); ++i)
      polygon_err.push_back((row.polygon[i] - area.polygon[i] - HamlynShift(row.frame) + HamlynShift(0)).norm());
  }
  std::sort(polygon_err.begin(), polygon_err.end());
  std::sort(centre_z.begin(), centre_z.end());
  std::cout << "[hamlyn safety-volume] volume shown in " << shown << "/" << kFrames << " frames, centre depth "
            << centre_z[centre_z.size() / 2] << " mm (" << centre_z.front() << "–" << centre_z.back()
            << "), area vertices off the true shift: median " << polygon_err[polygon_err.size() / 2] << " px, max "
            << polygon_err.back() << " px\n";
  EXPECT_GE(shown, kFrames - 2);
  EXPECT_LE(polygon_err[polygon_err.size() / 2], 0.5);
  EXPECT_LE(polygon_err.back(), 2.0);
  // The volume sits where the clicked point's tissue is: its centre within 5 mm of the POI's
  // depth (the area is a 30 px ≈ 8 mm disc of a curved heart), and it does not wander: ≤ 1 mm.
  EXPECT_NEAR(centre_z[centre_z.size() / 2], z[z.size() / 2], 5.0);
  EXPECT_LE(centre_z.back() - centre_z.front(), 1.0);

  // stereo on the raw pair with its mask.
  StereoOptions st;
  st.left = (hamlyn / "f7_dynamic_deint_L_0100.png").string();
  st.right = (hamlyn / "f7_dynamic_deint_R_0100.png").string();
  st.mask = (hamlyn / "f7_dynamic_deint_mask_0100.png").string();
  st.calibration = c.out;
  st.out = (dir / "heart.ply").string();
  const StageResult depth = RunStereo(st);
  ASSERT_TRUE(depth.ok()) << depth.message;
  EXPECT_TRUE(fs::exists(dir / "depth.tiff"));
  EXPECT_GE(depth.metrics.value("valid_fraction", 0.0), 0.95) << depth.metrics.dump();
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
