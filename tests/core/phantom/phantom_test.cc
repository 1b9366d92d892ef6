#include <cstdio>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/process.h"
#include "core/geometry/surface_repair.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/io/mesh_io.h"
#include "core/io/video.h"
#include "core/geometry/rasterizer.h"
#include "core/io/pose_csv.h"
#include "core/io/tissue_motion.h"
#include "core/phantom/annotate_sim.h"
#include "core/phantom/phantom.h"
#include "core/prep/prepare.h"
#include "tests/test_util.h"

namespace resectar::phantom {
namespace {

using test::TempDir;
namespace fs = std::filesystem;

PhantomOptions Small() {
  PhantomOptions o;
  o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
  o.width = 320;
  o.height = 180;
  o.exploration_s = 4;
  o.live_s = 4;
  o.fps = 5;
  return o;
}

std::vector<std::vector<double>> ReadCsv(const fs::path& path) {
  std::istringstream in(base::ReadFileBytes(path));
  std::string line;
  std::getline(in, line);  // header
  std::vector<std::vector<double>> rows;
  while (std::getline(in, line)) {
    std::vector<double> row;
    std::stringstream ls(line);
    std::string cell;
    while (std::getline(ls, cell, ',')) row.push_back(std::atof(cell.c_str()));
    rows.push_back(row);
  }
  return rows;
}

TEST(Phantom, SameOptionsSameBytes) {
  TempDir a, b;
  GeneratePhantom(a / "case", Small());
  GeneratePhantom(b / "case", Small());
  int compared = 0;
  for (const auto& e : fs::recursive_directory_iterator(a / "case")) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), a / "case");
    ASSERT_TRUE(fs::exists(b / "case" / rel)) << rel;
    EXPECT_EQ(base::ReadFileBytes(e.path()), base::ReadFileBytes(b / "case" / rel)) << rel;
    // No absolute paths of the machine in any file.
    EXPECT_EQ(base::ReadFileBytes(e.path()).find((a / "case").string()), std::string::npos) << rel;
    ++compared;
  }
  EXPECT_GT(compared, 12);
  TempDir c;
  PhantomOptions other = Small();
  other.seed = 2;
  GeneratePhantom(c / "case", other);
  EXPECT_NE(base::ReadFileBytes(a / "case" / "preop" / "organ.stl"), base::ReadFileBytes(c / "case" / "preop" / "organ.stl"));
}

// The CalculiX truth (coarse, 10 mm elements: seconds) gives the same bytes twice too — ccx runs
// single-threaded and its dated .frd is not kept — and records its model, draws and checks.
TEST(Phantom, FemTruthSameOptionsSameBytes) {
  if (base::FindProgram("ccx").empty() || base::FindProgram("tetgen").empty()) GTEST_SKIP() << "ccx or tetgen missing";
  PhantomOptions o = Small();
  o.deformation_model = PhantomOptions::DeformationModel::kFem;
  o.fem_element_mm = 10.0;
  TempDir a, b;
  GeneratePhantom(a / "case", o);
  GeneratePhantom(b / "case", o);
  int compared = 0;
  for (const auto& e : fs::recursive_directory_iterator(a / "case")) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), a / "case");
    if (rel.begin()->string() == "reports" || rel.begin()->string() == "logs") continue;  // times
    ASSERT_TRUE(fs::exists(b / "case" / rel)) << rel;
    EXPECT_EQ(base::ReadFileBytes(e.path()), base::ReadFileBytes(b / "case" / rel)) << rel;
    ++compared;
  }
  EXPECT_TRUE(fs::exists(a / "case" / "ground_truth" / "fem" / "job.inp"));
  EXPECT_TRUE(fs::exists(a / "case" / "ground_truth" / "fem" / "job.dat"));
  EXPECT_FALSE(fs::exists(a / "case" / "ground_truth" / "fem" / "job.frd"));
  const auto truth = nlohmann::json::parse(base::ReadFileBytes(a / "case" / "ground_truth" / "truth.json"));
  EXPECT_EQ(truth["deformation"]["model"], "fem");
  EXPECT_LT(truth["deformation"]["checks"]["truth_volume_change"]["p95"].get<double>(), 0.05);
  const auto phantom = nlohmann::json::parse(base::ReadFileBytes(a / "case" / "phantom.json"));
  EXPECT_EQ(phantom["deformation_model"], "fem");
  EXPECT_EQ(PhantomOptions::FromJson(phantom, "phantom.json").deformation_model, PhantomOptions::DeformationModel::kFem);
  EXPECT_GT(compared, 12);

  // The preop-only files (as the sample is committed) hold the solved truth, phantom_fem.json;
  // regenerating the videos and truth from it, without solving, gives the solved phantom's bytes.
  PhantomOptions p = o;
  p.preop_only = true;
  TempDir c;
  GeneratePhantom(c / "case", p);
  EXPECT_FALSE(fs::exists(c / "case" / "ground_truth"));
  EXPECT_FALSE(fs::exists(c / "case" / ".fem-solve"));
  ASSERT_TRUE(fs::exists(c / "case" / "phantom_fem.json"));
  EXPECT_EQ(base::ReadFileBytes(c / "case" / "phantom_fem.json"), base::ReadFileBytes(a / "case" / "phantom_fem.json"));
  fs::copy(c / "case", c / "tampered", fs::copy_options::recursive);
  const std::vector<std::string> added = RestorePhantomCase(c / "case");
  EXPECT_FALSE(fs::exists(c / "case" / "ground_truth" / "fem" / "job.dat"));  // not solved again
  int restored = 0;
  for (const std::string& rel : added) {
    if (rel.rfind("ground_truth/fem/", 0) == 0) continue;
    ASSERT_TRUE(fs::exists(a / "case" / rel)) << rel;
    EXPECT_EQ(base::ReadFileBytes(c / "case" / rel), base::ReadFileBytes(a / "case" / rel)) << rel;
    ++restored;
  }
  EXPECT_GT(restored, 10);
  // A solution for other options is refused, naming the file.
  auto solution = nlohmann::json::parse(base::ReadFileBytes(c / "tampered" / "phantom_fem.json"));
  solution["phantom"]["seed"] = 99;
  base::WriteFileAtomic(c / "tampered" / "phantom_fem.json", solution.dump());
  try {
    RestorePhantomCase(c / "tampered");
    ADD_FAILURE() << "a solution for other options was used";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("phantom_fem.json was solved for other phantom options"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(c / "tampered" / "ground_truth"));
}

TEST(Phantom, CaseIsCompleteAndConsistent) {
  TempDir dir;
  const fs::path out = dir / "case";
  GeneratePhantom(out, Small());
  const io::Description d = io::Describe(out);
  EXPECT_TRUE(d.ok()) << (d.errors.empty() ? "" : d.errors.front());
  const io::CaseManifest m = io::LoadCase(out);
  ASSERT_EQ(m.tumours.size(), 2u);
  // Videos: the frame counts and size of the options.
  io::VideoReader ex = io::VideoReader::OpenFile(out / m.exploration_video);
  EXPECT_EQ(ex.info().frame_count, 20);
  EXPECT_EQ(ex.info().width, 320);
  // Truth: tumours inside the intra-operative organ, strain bounded.
  const nlohmann::json truth = nlohmann::json::parse(base::ReadFileBytes(out / "ground_truth" / "truth.json"));
  EXPECT_LE(truth["deformation"]["max_edge_strain"].get<double>(), 0.16);
  EXPECT_GT(truth["deformation"]["max_edge_strain"].get<double>(), 0.03);
  const auto organ = io::ReadMesh(out / "ground_truth" / "organ.vtp").mesh;
  const geometry::SurfaceQuery q(organ);
  for (const auto& t : truth["tumours"]) {
    const auto c = t["centroid_scene_mm"];
    EXPECT_TRUE(q.Inside(Eigen::Vector3d(c[0], c[1], c[2])));
    EXPECT_GE(t["diameter_mm"].get<double>(), 4.0);
    EXPECT_LE(t["diameter_mm"].get<double>(), 10.0);
    EXPECT_GE(t["depth_mm"].get<double>(), 1.5);  // 2 mm minimum, measured to the rest surface
  }
  // Poses: one per frame; the organ is seen in the exploration, and not during the blackout.
  const auto poses = ReadCsv(out / "ground_truth" / "exploration_camera_from_scene.csv");
  EXPECT_EQ(poses.size(), 20u);
  const auto vis = ReadCsv(out / "ground_truth" / "visible_fraction.csv");
  ASSERT_EQ(vis.size(), 40u);
  int seen = 0;
  for (std::size_t i = 0; i < 20; ++i) seen += vis[i][2] > 0.3;
  EXPECT_GE(seen, 18);
  // Ports are in front of the scope at frame 0 (positive z in its frame) and above the organ.
  const nlohmann::json ports = nlohmann::json::parse(base::ReadFileBytes(out / "ports.json"));
  EXPECT_EQ(ports["frame"], 0);
  EXPECT_EQ(ports["ports"].size(), 2u);
  // The model preparation runs on it.
  const prep::PrepareResult r = prep::RunPrepare(out, {});
  EXPECT_TRUE(r.ok);
}

TEST(Phantom, TrueRingsLieOnTheTrueOrganForEveryTumourAndPort) {
  TempDir dir;
  GeneratePhantom(dir / "case", Small());
  const auto organ = io::ReadMesh(dir / "case" / "ground_truth" / "organ.vtp").mesh;
  const geometry::SurfaceQuery q(organ);
  const nlohmann::json rings = nlohmann::json::parse(base::ReadFileBytes(dir / "case" / "ground_truth" / "rings.json"));
  ASSERT_EQ(rings["rings"].size(), 4u);  // 2 tumours × 2 ports
  for (const auto& ring : rings["rings"]) {
    ASSERT_EQ(ring["status"], "ok") << ring["message"];
    ASSERT_GE(ring["loops"].size(), 1u);
    // A ring around a margin of 2 + 5 mm radius or more: tens of mm long.
    EXPECT_GT(ring["perimeter_mm"].get<double>(), 2 * M_PI * 7.0 * 0.9);
    for (const auto& p : ring["loops"][0]) {
      EXPECT_LT(q.Distance(Eigen::Vector3d(p[0], p[1], p[2])), 0.01);  // [mm]
    }
  }
}

TEST(Phantom, StereoAddsARightCameraAndRightEyeVideos) {
  TempDir dir;
  PhantomOptions o = Small();
  o.stereo = true;
  o.live_s = 2;
  GeneratePhantom(dir / "case", o);
  const io::CaseManifest m = io::LoadCase(dir / "case");
  ASSERT_FALSE(m.exploration_video_right.empty());
  const io::Calibration c = io::ReadCalibration(dir / "case" / m.calibration);
  ASSERT_TRUE(c.is_stereo());
  EXPECT_NEAR(c.stereo->baseline_mm(), 5.0, 1e-9);
  EXPECT_EQ(io::VideoReader::OpenFile(dir / "case" / m.exploration_video_right).info().frame_count, 20);
  EXPECT_EQ(io::VideoReader::OpenFile(dir / "case" / m.live_video_right).info().frame_count, 10);
  // The two eyes see the scene from different places: their frames differ.
  cv::Mat l, r;
  io::VideoReader::OpenFile(dir / "case" / m.exploration_video).Read(&l);
  io::VideoReader::OpenFile(dir / "case" / m.exploration_video_right).Read(&r);
  EXPECT_GT(cv::norm(l, r, cv::NORM_L1) / l.total(), 5.0);
}

TEST(Phantom, PreopOnlyWritesTheSameSmallFilesAsTheFullCase) {
  TempDir a, b;
  GeneratePhantom(a / "case", Small());
  PhantomOptions o = Small();
  o.preop_only = true;
  const PhantomResult r = GeneratePhantom(b / "case", o);
  EXPECT_FALSE(fs::exists(b / "case" / "video"));
  EXPECT_FALSE(fs::exists(b / "case" / "ground_truth"));
  int compared = 0;
  for (const auto& rel : r.outputs) {
    EXPECT_EQ(base::ReadFileBytes(a / "case" / rel), base::ReadFileBytes(b / "case" / rel)) << rel;
    ++compared;
  }
  EXPECT_GE(compared, 6);  // case.json, phantom.json, ports.json, calibration, organ, 2 tumours
  // phantom.json gives back the options.
  const PhantomOptions back = PhantomOptions::FromJson(
      nlohmann::json::parse(base::ReadFileBytes(b / "case" / "phantom.json")), "phantom.json");
  EXPECT_EQ(back.ToJson(), Small().ToJson());
  EXPECT_THROW(PhantomOptions::FromJson(nlohmann::json{{"num_tumours", 9}}, "p.json"), base::FormatError);
  EXPECT_THROW(PhantomOptions::FromJson(nlohmann::json{{"fps", "fast"}}, "p.json"), base::FormatError);
}

TEST(Phantom, BackgroundDetailZeroMakesTheSurroundingsFeatureless) {
  TempDir a, b;
  PhantomOptions o = Small();
  o.noise_sigma = 0;
  o.live_s = 2;
  GeneratePhantom(a / "case", o);
  o.background_detail = 0.0;
  GeneratePhantom(b / "case", o);
  cv::Mat full, flat;
  io::VideoReader::OpenFile(a / "case" / "video" / "live.avi").Read(&full);
  io::VideoReader::OpenFile(b / "case" / "video" / "live.avi").Read(&flat);
  // Texture strength off the organ: the mean gradient magnitude over lit, not-red pixels (the
  // organ is deep red), away from the organ's edge and the field stop.
  auto detail = [](const cv::Mat& img) {
    cv::Mat g, dx, dy, f;
    cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
    cv::Sobel(g, dx, CV_32F, 1, 0);
    cv::Sobel(g, dy, CV_32F, 0, 1);
    cv::Mat mag;
    cv::magnitude(dx, dy, mag);
    img.convertTo(f, CV_32FC3);
    std::vector<cv::Mat> ch;
    cv::split(f, ch);
    cv::Mat background = (ch[2] > 40) & (ch[2] < 2.0 * ch[1]);
    cv::erode(background, background, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(9, 9)));
    EXPECT_GT(cv::countNonZero(background), 500);
    return cv::mean(mag, background)[0];
  };
  EXPECT_LT(detail(flat), 0.5 * detail(full));
}

TEST(SimulatedOperator, WritesValidAnnotationsCloseToTheTruth) {
  TempDir dir;
  PhantomOptions po = Small();
  po.width = 640;
  po.height = 360;
  po.live_s = 2;
  GeneratePhantom(dir / "case", po);
  SimulateAnnotationOptions o;
  o.keyframes = {0, 5, 10, 15, 19};
  const SimulatedAnnotations a = SimulateAnnotations(dir / "case", o);
  io::AnnotationContext ctx = io::CaseAnnotationContext(dir / "case");
  ctx.keyframes = {0, 5, 10, 15, 19};
  // Valid as a person's files would have to be.
  io::ParseContours(io::ToJson(a.contours), "contours.json", ctx);
  io::ParseInit(io::ToJson(a.init), "init.json", ctx);
  io::ParseCrop(io::ToJson(a.crop), "crop.json", ctx);
  EXPECT_EQ(a.contours.keyframes.size(), 4u);
  EXPECT_EQ(a.init.frame, 0);  // ports.json's frame is a keyframe: the reference
  EXPECT_GE(a.init.pairs.size(), 4u);
  // Strokes run along the true silhouette: a few px off, never on it exactly, never far.
  const auto poses = io::ReadPoseCsv(dir / "case" / "ground_truth" / "exploration_camera_from_scene.csv");
  const auto organ = io::ReadMesh(dir / "case" / "ground_truth" / "organ.vtp").mesh;
  const geometry::PinholeCamera cam = io::ToPinhole(io::ReadCalibration(dir / "case" / "calibration" / "camera.yml").left);
  double sum = 0;
  int n = 0;
  for (const auto& k : a.contours.keyframes) {
    geometry::RenderBuffers b;
    geometry::Rasterize(organ, poses[k.frame].camera_from_scene, cam, &b);
    cv::Mat outside(cam.height, cam.width, CV_8U);
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x) outside.at<unsigned char>(y, x) = b.covered(x, y) ? 255 : 0;
    cv::Mat edge, dist;
    cv::Canny(outside, edge, 50, 150);
    cv::distanceTransform(255 - edge, dist, cv::DIST_L2, 3);
    for (const auto& s : k.strokes)
      for (const auto& p : s) {
        const float d = dist.at<float>(static_cast<int>(std::lround(p.y())), static_cast<int>(std::lround(p.x())));
        EXPECT_LT(d, 4.5 * o.stroke_offset_px);
        sum += d;
        ++n;
      }
  }
  ASSERT_GT(n, 50);
  EXPECT_GT(sum / n, 0.3);                     // a person's imprecision
  EXPECT_LT(sum / n, 1.5 * o.stroke_offset_px);  // but along the silhouette
  // The lasso keeps the whole organ of the reference keyframe.
  geometry::RenderBuffers b;
  geometry::Rasterize(organ, poses[a.init.frame].camera_from_scene, cam, &b);
  std::vector<cv::Point2f> poly;
  for (const auto& p : a.crop.lassos[0].polygon) poly.emplace_back(p.x(), p.y());
  int organ_px = 0, kept = 0;
  for (int y = 0; y < cam.height; y += 3)
    for (int x = 0; x < cam.width; x += 3)
      if (b.covered(x, y)) {
        ++organ_px;
        kept += cv::pointPolygonTest(poly, cv::Point2f(x, y), false) >= 0;
      }
  EXPECT_GE(kept, 0.995 * organ_px);
  // Same seed, same annotations.
  EXPECT_EQ(io::ToJson(SimulateAnnotations(dir / "case", o).contours), io::ToJson(a.contours));
}

TEST(Phantom, RefusesANonEmptyFolderAndBadOptions) {
  TempDir dir;
  test::WriteBytes(dir / "x.txt", "keep");
  EXPECT_THROW(GeneratePhantom(dir.path(), Small()), base::InputError);
  EXPECT_EQ(base::ReadFileBytes(dir / "x.txt"), "keep");
  PhantomOptions o = Small();
  o.num_tumours = 9;
  EXPECT_THROW(GeneratePhantom(dir / "new", o), base::InputError);
}

}  // namespace
}  // namespace resectar::phantom

// Periodic tissue motion and the true depth maps (issue 19 item 4): the heartbeat's path has the
// seed's peak-to-peak amplitude and starts at rest; each live frame's depth map is the moved
// organ's depth along the pixels' rays (not the resting organ's).
namespace resectar::phantom {
namespace {

TEST(Phantom, HeartbeatMovesTheTissueAndTheDepthMapsFollowIt) {
  const TempDir tmp;
  const fs::path dir = tmp / "case";
  PhantomOptions o;
  o.deformation_model = PhantomOptions::DeformationModel::kAnalytic;
  o.stereo = true;
  o.width = 320;
  o.height = 180;
  o.exploration_s = 2.0;
  o.live_s = 2.0;
  o.motion = io::TissueMotion::Kind::kHeartbeat;
  o.depth_maps = true;
  o.area_masks = true;
  GeneratePhantom(dir, o);
  const io::TissueMotion motion = io::ReadCaseTissueMotion(dir / "ground_truth");
  ASSERT_TRUE(motion.moving());
  ASSERT_EQ(motion.path.size(), 30u);
  EXPECT_EQ(motion.path[0].norm(), 0.0);
  // 2.4 beats at 15 fps: the sampled x path spans the 10.4 mm peak to peak within a sample's step.
  double lo = 1e9, hi = -1e9;
  for (const auto& u : motion.path) {
    lo = std::min(lo, u.x());
    hi = std::max(hi, u.x());
  }
  EXPECT_NEAR(hi - lo, 10.4, 1.5);
  // The JSON round trip of phantom.json keeps the motion.
  EXPECT_EQ(PhantomOptions::FromJson(o.ToJson(), "phantom.json").motion, io::TissueMotion::Kind::kHeartbeat);

  const io::Calibration cal = io::ReadCalibration(dir / "calibration" / "camera.yml");
  const geometry::TriMesh rest = io::ReadMesh(dir / "ground_truth" / "organ.vtp").mesh;
  const auto live = io::ReadPoseCsv(dir / "ground_truth" / "live_camera_from_scene.csv");
  const int frame = 3;  // near the first beat's peak, before the instruments come in
  ASSERT_GT(motion.path[frame].norm(), 3.0);
  geometry::TriMesh moved = rest;
  moved.V = motion.Moved(rest.V, frame);
  const cv::Mat depth = cv::imread((dir / "ground_truth" / "depth" / "live_000003.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(depth.type(), CV_16U);
  ASSERT_EQ(depth.cols, 320);
  const Eigen::Isometry3d scene_from_camera = live[frame].camera_from_scene.inverse();
  int compared = 0, agree = 0, moved_apart = 0;
  for (int y = 10; y < 170; y += 8)
    for (int x = 10; x < 310; x += 8) {
      const double z = depth.at<unsigned short>(y, x) / 100.0;
      if (z <= 0) continue;
      std::vector<cv::Point2d> in{{static_cast<double>(x), static_cast<double>(y)}}, out;
      cv::undistortPoints(in, out, io::CameraMatrix(cal.left), io::DistortionRow(cal.left));
      const Eigen::Vector3d dir_scene = scene_from_camera.linear() * Eigen::Vector3d(out[0].x, out[0].y, 1.0);
      Eigen::Vector3d hit, hit_rest;
      if (!geometry::FirstHit(moved, scene_from_camera.translation(), scene_from_camera.translation() + dir_scene, &hit)) continue;
      const double z_true = (live[frame].camera_from_scene * hit).z();
      if (std::abs(z_true - z) > 5.0) continue;  // a silhouette pixel's neighbour: not comparable
      ++compared;
      agree += std::abs(z_true - z) < 0.3;
      if (geometry::FirstHit(rest, scene_from_camera.translation(), scene_from_camera.translation() + dir_scene, &hit_rest))
        moved_apart += std::abs((live[frame].camera_from_scene * hit_rest).z() - z) > 1.0;
    }
  std::printf("heartbeat frame %d: |u| %.2f mm; depth map within 0.3 mm of the moved organ at %d of %d pixels, "
              "> 1 mm from the resting organ at %d\n", frame, motion.path[frame].norm(), agree, compared, moved_apart);
  ASSERT_GT(compared, 100);
  EXPECT_GE(agree, 0.95 * compared) << agree << " of " << compared;  // 0.01 mm units, 0.3 mm: the mesh's rasterisation
  EXPECT_GT(moved_apart, 20);  // the tissue moved: the resting organ is elsewhere

  // The safety area's true mask: the 8 mm patch about where frame 0's optical axis meets the organ
  // (the motion's centre), following the tissue; empty in the lens-cleaning blackout (22–23).
  auto mask_at = [&](int f) {
    char name[48];
    std::snprintf(name, sizeof(name), "live_%06d.png", f);
    return cv::imread((dir / "ground_truth" / "safety_area" / name).string(), cv::IMREAD_GRAYSCALE);
  };
  for (int f : {0, 3}) {
    const cv::Mat mask = mask_at(f);
    ASSERT_FALSE(mask.empty());
    const Eigen::Vector3d c = live[f].camera_from_scene * motion.Moved(motion.centre, f);
    std::vector<cv::Point2f> px;
    cv::projectPoints(std::vector<cv::Point3f>{cv::Point3f(c.x(), c.y(), c.z())}, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0),
                      io::CameraMatrix(cal.left), io::DistortionRow(cal.left), px);
    EXPECT_EQ(mask.at<unsigned char>(cv::Point(px[0])), 255) << "frame " << f;
    // About π (8 mm)² seen at ~75 mm: a disc of ~30 px radius at this size, not the whole organ.
    EXPECT_GT(cv::countNonZero(mask), 500) << "frame " << f;
    EXPECT_LT(cv::countNonZero(mask), 8000) << "frame " << f;
  }
  EXPECT_EQ(cv::countNonZero(mask_at(22)), 0);
}

}  // namespace
}  // namespace resectar::phantom
