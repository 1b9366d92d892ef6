// `reconstruct` end to end on a small phantom (against its truth), and its fault cases: a video
// without texture, a video shorter than the keyframe intervals, colmap missing, COLMAP finding
// no model. Each fault is a clear message, and nothing is left in the case as a result.
#include "core/recon/reconstruct.h"

#include <cstdlib>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/process.h"
#include "core/eval/evaluate.h"
#include "core/geometry/shapes.h"
#include "core/io/calibration.h"
#include "core/io/mesh_io.h"
#include "core/io/case_manifest.h"
#include "core/phantom/phantom.h"
#include "tests/test_util.h"

namespace resectar::recon {
namespace {

namespace fs = std::filesystem;

// A case of a given video (frames made by `frame(i)`), 320×240, with a calibration.
void MakeVideoCase(const fs::path& dir, int frames, const std::function<cv::Mat(int)>& frame) {
  fs::create_directories(dir / "video");
  cv::VideoWriter w((dir / "video" / "exploration.avi").string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 15,
                    cv::Size(320, 240));
  ASSERT_TRUE(w.isOpened());
  for (int i = 0; i < frames; ++i) w.write(frame(i));
  w.release();
  io::Calibration c;
  c.left.width = 320;
  c.left.height = 240;
  c.left.K << 300, 0, 159.5, 0, 300, 119.5, 0, 0, 1;
  c.left.distortion = Eigen::VectorXd::Zero(5);
  io::WriteCalibration(dir / "calibration" / "camera.yml", c);
  io::WriteMesh(dir / "preop" / "organ.stl", geometry::MakeIcosphere(3, 40.0), io::Space::kRAS);
  io::CaseManifest m;
  m.name = "fault";
  m.organ = "preop/organ.stl";
  m.preop_space = "RAS";
  m.calibration = "calibration/camera.yml";
  m.exploration_video = "video/exploration.avi";
  io::SaveCase(dir, m);
}

bool HasResults(const fs::path& dir) {
  return fs::exists(dir / "keyframes") || fs::exists(dir / "cloud") || fs::exists(dir / "sfm") ||
         fs::exists(dir / ".reconstruct.partial");
}

TEST(Reconstruct, SmallPhantomPosesTheKeyframesAndFitsTheTruth) {
  test::TempDir dir;
  // At the default resolution (at 640×360 SIFT finds too little on the capsule), with a shorter
  // survey than the default case's.
  phantom::PhantomOptions o;
  o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
  o.exploration_s = 14;
  o.live_s = 2;
  phantom::GeneratePhantom(dir / "case", o);
  const ReconstructResult r = RunReconstruct(dir / "case", {});
  ASSERT_TRUE(r.ok) << r.message;
  const int chosen = r.metrics["keyframes_chosen"], posed = r.metrics["keyframes_posed"];
  EXPECT_GE(posed, chosen - 1);  // every keyframe but at most one
  EXPECT_TRUE(fs::exists(dir / "case" / "cloud" / "dense.ply"));
  EXPECT_FALSE(fs::exists(dir / "case" / ".reconstruct.partial"));
  // Against the truth after the similarity alignment: the target for the default case.
  const eval::EvaluateResult e = eval::RunEvaluate(dir / "case", {});
  ASSERT_TRUE(e.metrics.contains("cloud_error_mm")) << e.message;
  EXPECT_LT(e.metrics["cloud_error_mm"]["median"].get<double>(), 0.5);
  // p95: the default 24 s survey gives 0.5 mm (target 2 mm); this shorter one has keyframes
  // farther apart, so wider pairs, and about 3 mm.
  EXPECT_LT(e.metrics["cloud_error_mm"]["p95"].get<double>(), 3.5);
  EXPECT_GT(e.metrics["cloud_organ_points"].get<int>(), 10000);
  // Keyframes are annotatable: keyframes.json lists them with poses.
  const auto keyframes = ReadKeyframes(dir / "case");
  EXPECT_EQ(static_cast<int>(keyframes.size()), posed);
}

TEST(Reconstruct, VideoWithoutTextureFailsClearly) {
  test::TempDir dir;
  MakeVideoCase(dir / "case", 30, [](int) {
    cv::Mat m(240, 320, CV_8UC3, cv::Scalar(60, 70, 150)), n(240, 320, CV_8UC3);
    cv::randn(n, 0, 2);
    return cv::Mat(m + n);
  });
  const ReconstructResult r = RunReconstruct(dir / "case", {});
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("no texture"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("exploration.avi"), std::string::npos) << r.message;
  EXPECT_FALSE(HasResults(dir / "case"));
}

TEST(Reconstruct, VideoShorterThanTheIntervalsIsRefused) {
  test::TempDir dir;
  MakeVideoCase(dir / "case", 5, [](int i) { return cv::Mat(240, 320, CV_8UC3, cv::Scalar(i, 2 * i, 3 * i)); });
  try {
    RunReconstruct(dir / "case", {});
    FAIL() << "no error";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("5 frames, fewer than the 12"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(HasResults(dir / "case"));
}

// Frames of unrelated random blobs: texture, but nothing SfM can match across frames.
cv::Mat RandomBlobs(int i) {
  cv::Mat m(240, 320, CV_8UC3);
  cv::RNG rng(1000 + i);
  rng.fill(m, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(m, m, cv::Size(0, 0), 2.0);
  cv::normalize(m, m, 0, 255, cv::NORM_MINMAX);
  return m;
}

TEST(Reconstruct, MissingColmapNamesTheDebianPackage) {
  test::TempDir dir;
  MakeVideoCase(dir / "case", 30, RandomBlobs);
  const std::string path = std::getenv("PATH") ? std::getenv("PATH") : "";
  setenv("PATH", (dir / "nothing").c_str(), 1);
  try {
    RunReconstruct(dir / "case", {});
    setenv("PATH", path.c_str(), 1);
    FAIL() << "no error";
  } catch (const base::ExternalProgramError& e) {
    setenv("PATH", path.c_str(), 1);
    EXPECT_NE(std::string(e.what()).find("colmap"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("apt"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(HasResults(dir / "case"));
}

TEST(Reconstruct, ColmapFindingNoModelIsAFailedResultAfterOneRetry) {
  if (base::FindProgram("colmap").empty()) GTEST_SKIP() << "colmap is not installed (scripts/setup.sh installs it)";
  test::TempDir dir;
  MakeVideoCase(dir / "case", 30, RandomBlobs);
  ReconstructOptions o;
  o.keyframes.intervals = 6;
  const ReconstructResult r = RunReconstruct(dir / "case", o);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("COLMAP"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find("retrying with 12"), std::string::npos) << r.message;
  EXPECT_EQ(r.metrics["sfm_attempts"], 2);
  EXPECT_FALSE(HasResults(dir / "case"));
}

TEST(Reconstruct, ColmapTimeoutStopsItAndFails) {
  if (base::FindProgram("colmap").empty()) GTEST_SKIP() << "colmap is not installed (scripts/setup.sh installs it)";
  test::TempDir dir;
  MakeVideoCase(dir / "case", 30, RandomBlobs);
  ReconstructOptions o;
  o.keyframes.intervals = 6;
  o.sfm.timeout_s = 0.05;
  o.retry = false;
  const ReconstructResult r = RunReconstruct(dir / "case", o);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("timed out"), std::string::npos) << r.message;
  EXPECT_FALSE(HasResults(dir / "case"));
}

}  // namespace
}  // namespace resectar::recon

namespace resectar::recon {
namespace {

// reconstruct --poses direct on a stereo phantom (issue 18's "odometry on a stereo phantom"):
// every frame tracked, the keyframes posed in mm, and the trajectory within bounds of the truth
// (evaluate's rigid APE). The default 24 s survey at 640×360 (seed 1): measured 2.09 mm mean,
// 5.50 mm max. (An 8 s survey of the same orbit, 3× the motion per frame, gives 14.6 mm: the
// odometry's limit, issue 18.)
TEST(Reconstruct, DirectOdometryOnAStereoPhantom) {
  test::TempDir dir;
  phantom::PhantomOptions o;
  o.deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
  o.stereo = true;
  o.width = 640;
  o.height = 360;
  o.live_s = 2;
  phantom::GeneratePhantom(dir / "case", o);
  ReconstructOptions ro;
  ro.poses = PoseSource::kDirect;
  const ReconstructResult r = RunReconstruct(dir / "case", ro);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.metrics["odometry_lost"].get<int>(), 0);
  EXPECT_GE(r.metrics["keyframes_posed"].get<int>(), 10);
  EXPECT_TRUE(fs::exists(dir / "case" / "keyframes" / "trajectory.csv"));
  const eval::EvaluateResult e = eval::RunEvaluate(dir / "case", {});
  ASSERT_TRUE(e.metrics.contains("odometry_trajectory")) << e.message;
  const double ape = e.metrics["odometry_trajectory"]["ape_mm"]["mean"], worst = e.metrics["odometry_trajectory"]["ape_mm"]["max"];
  std::cout << "[direct odometry, stereo phantom] APE mean " << ape << " mm, max " << worst << " mm; map anchors "
            << r.metrics["odometry_map_anchors"] << ", feature starts " << r.metrics["odometry_feature_starts"]
            << ", adjustment " << r.metrics.value("odometry_adjustment", nlohmann::json()).dump() << "\n";
  // The keyframe adjustment: 0.55 / 1.38 mm here (0.47 / 1.16 before the feature tracks; 2.09 /
  // 5.50 mm for the chain alone); the seed's 0.6 mm (seed 002 §4) is the bar for the mean.
  EXPECT_LE(ape, 0.6);
  EXPECT_LE(worst, 2.5);
  EXPECT_GE(r.metrics["odometry_map_anchors"].get<int>(), 1);
  const auto& ba = r.metrics.at("odometry_adjustment");
  EXPECT_TRUE(ba.at("adjusted").get<bool>()) << ba.at("message");
  EXPECT_GE(ba.at("pairs").get<int>(), r.metrics["odometry_keyframes"].get<int>() - 1);  // every keyframe tied to another
  EXPECT_LT(ba.at("rms_after_px").get<double>(), ba.at("rms_before_px").get<double>());
}

// Seed 5 with the same options, where the odometry failed before the feature tracks and the
// override (direct_odometry.h): APE mean 13.3 mm (chain alone 21.1), no frame lost and nothing in
// the report flagging it — in frames 214–235 the photometric minimum lies at near-zero motion
// on the organ's weakly textured side under the scope's light. Measured since: 1.10 mm mean,
// 2.56 max (the seed's 0.6 mm is met on seeds 1–4, 7, 9, not here).
TEST(Reconstruct, DirectOdometryWhereThePhotometricMinimumIsWrong) {
  test::TempDir dir;
  phantom::PhantomOptions o;
  o.deformation_model = phantom::PhantomOptions::DeformationModel::kAnalytic;
  o.stereo = true;
  o.width = 640;
  o.height = 360;
  o.live_s = 2;
  o.seed = 5;
  phantom::GeneratePhantom(dir / "case", o);
  ReconstructOptions ro;
  ro.poses = PoseSource::kDirect;
  const ReconstructResult r = RunReconstruct(dir / "case", ro);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.metrics["odometry_lost"].get<int>(), 0);
  const eval::EvaluateResult e = eval::RunEvaluate(dir / "case", {});
  ASSERT_TRUE(e.metrics.contains("odometry_trajectory")) << e.message;
  const double ape = e.metrics["odometry_trajectory"]["ape_mm"]["mean"], worst = e.metrics["odometry_trajectory"]["ape_mm"]["max"];
  std::cout << "[direct odometry, stereo phantom seed 5] APE mean " << ape << " mm, max " << worst
            << " mm; feature overrides " << r.metrics["odometry_feature_overrides"] << "\n";
  EXPECT_LE(ape, 1.5);
  EXPECT_LE(worst, 3.5);
  EXPECT_GE(r.metrics["odometry_feature_overrides"].get<int>(), 1);
}

}  // namespace
}  // namespace resectar::recon
