// Tracking-by-detection on a short 1280×720 phantom, against its truth: the database from 12
// exploration frames under their true poses with the true organ (the reference frame is the
// scene), every live frame tracked in order (the prior path on, as `track` runs it). Checks pose accuracy while confident, no
// confident pose while the organ is hidden (the lens-cleaning blackout), and recovery after it.
#include "core/track/tracker.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>

#include "core/io/calibration.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/video.h"
#include "core/phantom/phantom.h"
#include "tests/test_util.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

cv::Mat Undistorted(const cv::Mat& img, const io::CameraIntrinsics& c) {
  cv::Mat K = (cv::Mat_<double>(3, 3) << c.K(0, 0), 0, c.K(0, 2), 0, c.K(1, 1), c.K(1, 2), 0, 0, 1), D(c.distortion.size(), 1, CV_64F);
  for (Eigen::Index i = 0; i < c.distortion.size(); ++i) D.at<double>(static_cast<int>(i)) = c.distortion[i];
  cv::Mat out;
  cv::undistort(img, out, K, D, K);
  return out;
}

// The pose's uncertainty at the organ: 150 inliers spread over a 60 mm organ at 100 mm give a
// fraction of a pixel at its middle; the same count packed into a 4 mm patch in one corner of
// the image leave the rotation/translation trade-off free, and the organ's middle across the
// image uncertain by more than the 1 px the tracker allows.
TEST(Tracker, PoseSigmaSaysWhenTheInliersCannotHoldTheOrgan) {
  const Eigen::Matrix3d K = (Eigen::Matrix3d() << 900, 0, 640, 0, 900, 360, 0, 0, 1).finished();
  const Eigen::Isometry3d T = Eigen::Isometry3d(Eigen::Translation3d(0, 0, 100));
  std::srand(7);
  auto uniform = [] { return std::rand() / static_cast<double>(RAND_MAX) - 0.5; };
  std::vector<Eigen::Vector3d> spread, packed;
  for (int i = 0; i < 150; ++i) {
    spread.emplace_back(60 * uniform(), 40 * uniform(), 10 * uniform());
    packed.emplace_back(-30 + 4 * uniform(), -20 + 4 * uniform(), 2 * uniform());
  }
  const Eigen::Vector3d middle(0, 0, 0);
  const double good = PoseSigmaPx(T, spread, K, 1.5, middle);
  const double bad = PoseSigmaPx(T, packed, K, 1.5, middle);
  std::printf("pose sigma at the organ's middle: spread inliers %.3f px, packed %.3f px\n", good, bad);
  EXPECT_LT(good, 0.3);
  EXPECT_GT(bad, 1.0);
  // Two points leave H singular, and a point behind the camera has no image position.
  EXPECT_FALSE(std::isfinite(PoseSigmaPx(T, {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 0)}, K, 1.0, middle)));
  EXPECT_FALSE(std::isfinite(PoseSigmaPx(T, spread, K, 1.0, Eigen::Vector3d(0, 0, -200))));
}

TEST(Tracker, FollowsTheOrganAndRecoversAfterTheBlackout) {
  const test::TempDir tmp;
  const fs::path dir = tmp / "case";
  phantom::PhantomOptions o;
  o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
  // The sample case's resolution: the tracker's confidence counts are set for it.
  o.width = 1280;
  o.height = 720;
  o.exploration_s = 4.0;
  o.live_s = 6.0;
  phantom::GeneratePhantom(dir, o);
  const io::Calibration calibration = io::ReadCalibration(dir / "calibration" / "camera.yml");
  const auto exploration = io::ReadPoseCsv(dir / "ground_truth" / "exploration_camera_from_scene.csv");
  const auto live = io::ReadPoseCsv(dir / "ground_truth" / "live_camera_from_scene.csv");
  const geometry::TriMesh organ = io::ReadMesh(dir / "ground_truth" / "organ.vtp").mesh;
  io::VideoReader ev = io::VideoReader::OpenFile(dir / "video" / "exploration.avi");
  std::vector<DatabaseView> views;
  const int n = static_cast<int>(ev.info().frame_count);
  for (int k = 0; k < 12; ++k) {
    const int f = k * (n - 1) / 11;
    ev.Seek(f);
    cv::Mat img;
    ASSERT_TRUE(ev.Read(&img));
    views.push_back({Undistorted(img, calibration.left), exploration[f].camera_from_scene});
  }
  TrackerOptions to;
  // The surroundings as the SfM points would give them: the phantom's tray is the plane z = −0.05
  // of the scene (sampled every 0.5 mm around the organ).
  std::vector<Eigen::Vector3d> tray;
  for (double x = -150; x <= 150; x += 0.5)
    for (double y = -150; y <= 150; y += 0.5) tray.emplace_back(x, y, -0.05);
  Tracker tracker(BuildFeatureDatabase(views, calibration.left.K, organ, tray), calibration.left, to);
  ASSERT_GT(tracker.database().size(), 500);
  {
    // A keyframe's own (distorted) frame: its true pose, confidently.
    ev.Seek(0);
    cv::Mat img;
    ASSERT_TRUE(ev.Read(&img));
    const TrackResult r0 = tracker.Track(img);
    EXPECT_EQ(r0.status, TrackStatus::kTracking);
    const Eigen::Isometry3d d = r0.camera_from_reference * exploration[0].camera_from_scene.inverse();
    EXPECT_LT(Eigen::AngleAxisd(d.linear()).angle() * 180.0 / M_PI, 0.3);
    EXPECT_LT((r0.camera_from_reference.translation() - exploration[0].camera_from_scene.translation()).norm(), 1.0);
  }
  // The truth's live events.
  const nlohmann::json truth = nlohmann::json::parse(std::ifstream(dir / "ground_truth" / "truth.json"));
  const double fps = truth["videos"]["live"]["fps"].get<double>();
  const double blackout0 = truth["live_events_s"]["blackout"][0].get<double>(), blackout1 = truth["live_events_s"]["blackout"][1].get<double>();
  // The organ's visible fraction per live frame (ground truth).
  std::map<int, double> visible_fraction;
  {
    std::ifstream in(dir / "ground_truth" / "visible_fraction.csv");
    std::string line;
    std::getline(in, line);
    while (std::getline(in, line)) {
      std::stringstream ss(line);
      std::string video, frame, value;
      std::getline(ss, video, ',');
      std::getline(ss, frame, ',');
      std::getline(ss, value, ',');
      if (video == "live") visible_fraction[std::stoi(frame)] = std::stod(value);
    }
  }
  tracker.Reset();  // the live video starts without the keyframe check's prior
  io::VideoReader lv = io::VideoReader::OpenFile(dir / "video" / "live.avi");
  cv::Mat frame;
  int confident = 0, confident_in_blackout = 0, frames = 0, visible = 0, first_after_blackout = -1;
  double worst_rot = 0.0, worst_trans = 0.0;
  for (int f = 0; lv.Read(&frame); ++f) {
    ++frames;
    const TrackResult r = tracker.Track(frame);
    const double t = f / fps;
    const bool blackout = t >= blackout0 && t < blackout1;
    const bool hidden = blackout || visible_fraction[f] < 0.05;
    if (!hidden && visible_fraction[f] < 0.3) continue;  // partly visible: neither (as evaluate)
    if (!hidden) ++visible;
    if (r.status != TrackStatus::kTracking) continue;
    if (hidden) {
      ++confident_in_blackout;
      continue;
    }
    ++confident;
    if (t >= blackout1 && first_after_blackout < 0) first_after_blackout = f;
    const Eigen::Isometry3d d = r.camera_from_reference * live[f].camera_from_scene.inverse();
    worst_rot = std::max(worst_rot, Eigen::AngleAxisd(d.linear()).angle() * 180.0 / M_PI);
    // Translation error at the organ: the scene origin (the organ's base) in the camera.
    worst_trans = std::max(worst_trans, (r.camera_from_reference.translation() - live[f].camera_from_scene.translation()).norm());
  }
  ASSERT_GT(frames, 60);
  std::printf("confident in %d of %d visible frames, %d while hidden; first after the blackout %d; worst %.2f deg, %.2f mm\n",
              confident, visible, confident_in_blackout, first_after_blackout, worst_rot, worst_trans);
  EXPECT_EQ(confident_in_blackout, 0);                       // no confident pose on a black frame
  EXPECT_GE(static_cast<double>(confident) / visible, 0.85);  // measured 55 of 61 (the organ leaving and re-entering the view)
  EXPECT_GE(first_after_blackout, 0);
  EXPECT_LE(first_after_blackout, static_cast<int>(std::ceil(blackout1 * fps)) + 1);  // back within a frame
  EXPECT_LT(worst_rot, 0.5) << "degrees";  // measured 0.17°
  EXPECT_LT(worst_trans, 1.0) << "mm";     // measured 0.08 mm
}

}  // namespace
}  // namespace resectar::track
