// roi-track end to end on a stereo phantom's live video (camera moving over the organ, tools,
// the organ leaving the view, the lens-cleaning blackout), measured by evaluate against the
// truth: the point of interest is the organ's surface point under the clicked pixel, carried by
// the true camera poses.
#include "core/track/roi_case.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/eval/evaluate.h"
#include "core/geometry/rasterizer.h"
#include "core/geometry/shading.h"
#include "core/io/calibration.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/video.h"
#include "core/io/tissue_motion.h"
#include "core/phantom/phantom.h"
#include "tests/core/track/live_stereo_phantom.h"
#include "tests/test_util.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

// The click, as an operator makes it (see the first test).
cv::Point OperatorClick(const fs::path& dir, const phantom::PhantomOptions& o) {
  // The click, as an operator makes it: on visible tissue detail well inside the organ — of the
  // points of live frame 0 at least 80 px inside the organ's true silhouette, the one whose
  // 80 px region, clear of the specular highlight, has the most corner-like detail.
  const io::Calibration cal = io::ReadCalibration(dir / "calibration" / "camera.yml");
  const auto live = io::ReadPoseCsv(dir / "ground_truth" / "live_camera_from_scene.csv");
  const geometry::TriMesh organ = io::ReadMesh(dir / "ground_truth" / "organ.vtp").mesh;
  geometry::RenderBuffers buf;
  geometry::Rasterize(organ, live[0].camera_from_scene, io::ToPinhole(cal.left), &buf);
  cv::Mat inside(buf.height, buf.width, CV_8U, cv::Scalar(0));
  for (int y = 0; y < buf.height; ++y)
    for (int x = 0; x < buf.width; ++x) inside.at<unsigned char>(y, x) = buf.covered(x, y) ? 255 : 0;
  inside = geometry::ApplyLensDistortion(inside, cal.left.K, cal.left.distortion);  // as the camera sees it
  cv::erode(inside, inside, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(161, 161)));
  io::VideoReader video = io::VideoReader::OpenFile(dir / "video" / "live.avi");
  cv::Mat frame0, grey;
  EXPECT_TRUE(video.Read(&frame0));
  cv::cvtColor(frame0, grey, cv::COLOR_BGR2GRAY);
  cv::Mat corners;  // Shi–Tomasi response: vessels and spots, not shading
  cv::cornerMinEigenVal(grey, corners, 5);
  double best = -1;
  cv::Point click;
  for (int y = 50; y < o.height - 50; y += 10)
    for (int x = 50; x < o.width - 50; x += 10) {
      if (!inside.at<unsigned char>(y, x)) continue;
      const cv::Mat region = grey(cv::Rect(x - 40, y - 40, 80, 80));
      double lo, hi;
      cv::minMaxLoc(region, &lo, &hi);
      if (hi > 225) continue;  // not on the specular highlight: its sheen is no tissue detail
      const double score = cv::mean(corners(cv::Rect(x - 40, y - 40, 80, 80)))[0];
      if (score > best) best = score, click = cv::Point(x, y);
    }
  EXPECT_GT(best, 0) << "the organ must fill a region in frame 0";
  return click;
}

TEST(RoiCase, TracksAClickedPointOfTheOrganInBothEyes) {
  const test::TempDir tmp;
  const fs::path dir = tmp / "case";
  const phantom::PhantomOptions o = test::LiveStereoPhantom();
  phantom::GeneratePhantom(dir, o);
  // The click, as an operator makes it: on visible tissue detail well inside the organ — of the
  // points of live frame 0 at least 80 px inside the organ's true silhouette, the one whose
  // 80 px region, clear of the specular highlight, has the most corner-like detail.
  const cv::Point click = OperatorClick(dir, o);
  RoiCaseOptions ro;
  ro.point = std::to_string(click.x) + "," + std::to_string(click.y);
  const LiveResult r = RunRoiTrack(dir, ro);
  ASSERT_TRUE(r.ok) << r.message;
  std::printf("roi-track at %s: %s\n", ro.point.c_str(), r.message.c_str());
  for (const char* f : {"roi/track.csv", "roi/roi.json", "roi/grid.avi", "roi/motion.png"}) EXPECT_TRUE(fs::exists(dir / f)) << f;
  const eval::EvaluateResult e = eval::RunEvaluate(dir, {});
  ASSERT_TRUE(e.metrics.contains("roi_poi_error_mm")) << e.metrics.dump(1);
  const auto& err = e.metrics["roi_poi_error_mm"];
  std::printf("POI error: median %.3f, p95 %.3f, max %.3f mm over %d of %d frames\n", err["median"].get<double>(),
              err["p95"].get<double>(), err["max"].get<double>(), e.metrics["roi_poi_frames"].get<int>(),
              e.metrics["roi_frames"].get<int>());
  EXPECT_LE(err["median"].get<double>(), 0.5) << "issue 19's POI target";
  EXPECT_LE(err["max"].get<double>(), 2.0) << "no frame reported triangulated may be far off (the clinical 5 mm with margin)";
  EXPECT_GE(e.metrics["roi_poi_frames"].get<int>(), e.metrics["roi_frames"].get<int>() / 3) << "tracked while in view";
  EXPECT_EQ(r.metrics["alarm_frames"].get<int>(), 0) << "the phantom's tissue is still in the live video: no deformation alarm";

  // A region that leaves the image, and a mono case: refused, roi/ untouched.
  const fs::file_time_type before = fs::last_write_time(dir / "roi" / "track.csv");
  RoiCaseOptions bad = ro;
  bad.point = "5,5";
  EXPECT_THROW(RunRoiTrack(dir, bad), base::InputError);
  bad.point = "5;5";
  EXPECT_THROW(RunRoiTrack(dir, bad), base::InputError);
  EXPECT_EQ(fs::last_write_time(dir / "roi" / "track.csv"), before);
}


// The same on a beating phantom (issue 19's ROI target on a 10-heartbeat-like trajectory at the
// live rate, seed 001 §3.3.2): the tissue under the click moves 10.4 × 7.8 × 8.0 mm peak to peak
// at 72 bpm while the camera pans; evaluate's truth moves with it (ground_truth/tissue_motion.json).
TEST(RoiCase, TracksAPointOfBeatingTissue) {
  const test::TempDir tmp;
  const fs::path dir = tmp / "case";
  phantom::PhantomOptions o = test::LiveStereoPhantom();
  o.motion = io::TissueMotion::Kind::kHeartbeat;
  phantom::GeneratePhantom(dir, o);
  RoiCaseOptions ro;
  const cv::Point click = OperatorClick(dir, o);
  ro.point = std::to_string(click.x) + "," + std::to_string(click.y);
  const LiveResult r = RunRoiTrack(dir, ro);
  ASSERT_TRUE(r.ok) << r.message;
  std::printf("roi-track on the beating phantom at %s: %s\n", ro.point.c_str(), r.message.c_str());
  const eval::EvaluateResult e = eval::RunEvaluate(dir, {});
  ASSERT_EQ(e.metrics["tissue_motion"], "heartbeat");
  ASSERT_TRUE(e.metrics.contains("roi_poi_error_mm")) << e.metrics.dump();
  const auto& err = e.metrics["roi_poi_error_mm"];
  std::printf("POI error on the beating phantom: median %.3f, p95 %.3f, max %.3f mm over %d of %d frames\n",
              err["median"].get<double>(), err["p95"].get<double>(), err["max"].get<double>(),
              e.metrics["roi_poi_frames"].get<int>(), e.metrics["roi_frames"].get<int>());
  EXPECT_LE(err["median"].get<double>(), 0.5) << "issue 19's POI target";
  EXPECT_LE(err["max"].get<double>(), 2.0);
  // Measured 38 of 120 frames (the still phantom: 60): the beat plus the pan loses the left eye
  // more often; a quarter is the floor.
  EXPECT_GE(e.metrics["roi_poi_frames"].get<int>(), e.metrics["roi_frames"].get<int>() / 4) << "tracked while in view";
}

}  // namespace
}  // namespace resectar::track
