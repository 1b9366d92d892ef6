// The stereo region tracker on the stereo phantom (phantom/stereo_scene.h) moved along a
// calf-heart-like trajectory (seed 001 §3.3.2: 10.4 × 7.8 × 8.0 mm peak to peak) at its real
// rate, 72 beats per minute filmed at 30 fps: the point of interest's 3D position against the
// truth (the sheet's surface point under the clicked pixel, carried by the true motion), and the
// deformation alarm silent, since the motion is rigid.
#include "core/track/stereo_roi.h"

#include <cmath>
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/base/error.h"
#include "core/calib/import.h"
#include "core/io/calibration.h"
#include "core/io/tissue_motion.h"
#include "core/phantom/stereo_scene.h"
#include "tests/test_util.h"
#include "tests/ucl_frame.h"

namespace resectar::track {
namespace {

namespace fs = std::filesystem;

// The heart's displacement at time t [mm] (io/tissue_motion.h, the phantom's --motion heartbeat):
// per axis a beat and its first harmonic, the seed's 10.4 × 7.8 × 8.0 mm peak to peak, 72 bpm.
Eigen::Vector3d Heartbeat(double t) {
  return io::TissueMotion::Path(io::TissueMotion::Kind::kHeartbeat, 10.4, 1.2, t);
}

TEST(StereoRoi, TracksThePointOfInterestThroughTenHeartbeats) {
  phantom::StereoSceneOptions o;
  o.specular = 0.2;
  const phantom::StereoScene ref = phantom::RenderStereoScene(o);
  const Eigen::Vector2d poi(300, 190);
  StereoRoiOptions so;
  StereoRoiTracker tracker(ref.calibration, ref.left, ref.right, poi, so);
  // The truth: the sheet's point under the clicked pixel (the true depth there).
  const cv::Mat K = io::CameraMatrix(ref.calibration.left), D = io::DistortionRow(ref.calibration.left);
  std::vector<cv::Point2d> in{{poi.x(), poi.y()}}, nrm;
  cv::undistortPoints(in, nrm, K, D);
  const double z = ref.depth.at<float>(static_cast<int>(poi.y()), static_cast<int>(poi.x()));
  ASSERT_GT(z, 0);
  const Eigen::Vector3d X0(nrm[0].x * z, nrm[0].y * z, z);
  std::printf("reference: POI %.2f %.2f %.2f mm (truth %.2f %.2f %.2f), rays %.3f px\n", tracker.reference().poi_mm.x(),
              tracker.reference().poi_mm.y(), tracker.reference().poi_mm.z(), X0.x(), X0.y(), X0.z(),
              tracker.reference().ray_gap_px);
  // The motion (seed 001 sends the POI's change to the robot) is measured with the reference's
  // own triangulation error subtracted; the position with it.
  const Eigen::Vector3d ref_offset = tracker.reference().poi_mm - X0;
  EXPECT_LT(ref_offset.norm(), 1.0) << "the initial triangulation";
  const int frames = 250;  // 10 beats at 72 bpm, 30 fps
  double sum2 = 0, abs2 = 0, worst = 0, ms = 0;
  int valid = 0, alarms = 0;
  for (int k = 1; k <= frames; ++k) {
    // The heart moves; the camera stays: the scene's left_from_default is the heart's motion.
    phantom::StereoSceneOptions ok = o;
    ok.seed = o.seed;  // the same tissue …
    ok.left_from_default = Eigen::Translation3d(Heartbeat(k / 30.0) - Heartbeat(0.0)) * Eigen::Isometry3d::Identity();
    const phantom::StereoScene s = phantom::RenderStereoScene(ok);
    const StereoRoiFrame f = tracker.Track(s.left, s.right);
    ms += f.ms;
    if (f.deformation_alarm) ++alarms;
    if (!f.poi_valid) continue;
    ++valid;
    const Eigen::Vector3d truth = ok.left_from_default * X0;
    const double e = (f.poi_mm - ref_offset - truth).norm();
    sum2 += e * e;
    abs2 += (f.poi_mm - truth).squaredNorm();
    worst = std::max(worst, e);
  }
  const double rms = std::sqrt(sum2 / std::max(1, valid)), rms_abs = std::sqrt(abs2 / std::max(1, valid));
  std::printf("10 heartbeats (%d frames): POI valid %d, motion RMS %.3f mm (worst %.3f), position RMS %.3f mm, "
              "alarms %d, %.2f ms per stereo frame (beside the renderer)\n",
              frames, valid, rms, worst, rms_abs, alarms, ms / frames);
  EXPECT_EQ(valid, frames);
  EXPECT_LE(rms, 0.5) << "issue 19's target: the motion (the compensation signal)";
  EXPECT_LE(rms_abs, 0.5) << "the position, the initial triangulation's error included";
  EXPECT_EQ(alarms, 0) << "rigid motion must not raise the deformation alarm";
}

TEST(StereoRoi, RefusesAMonoCalibrationAndARegionWithoutTexture) {
  phantom::StereoSceneOptions o;
  const phantom::StereoScene s = phantom::RenderStereoScene(o);
  io::Calibration mono = s.calibration;
  mono.right.reset();
  mono.stereo.reset();
  EXPECT_THROW(StereoRoiTracker(mono, s.left, s.right, {300, 190}, {}), base::InputError);
  cv::Mat flat_l(s.left.size(), s.left.type(), cv::Scalar(120, 120, 120)), flat_r = flat_l.clone();
  try {
    StereoRoiTracker(s.calibration, flat_l, flat_r, {300, 190}, {});
    ADD_FAILURE() << "a flat image has no depth to start from";
  } catch (const base::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("stereo depth"), std::string::npos) << e.what();
  }
  EXPECT_THROW(StereoRoiTracker(s.calibration, s.left, s.right, {10, 10}, {}), base::InputError);
}

// Real data: the UCL laparoscope's board frame 1095. A point of interest clicked on each of nine
// board corners spread over the board: its right-eye position (the initialisation's ESM of the
// left template in the right image) against the corner detected in the right image, and its
// triangulation against the corner triangulated from both detections.
TEST(SharedData, UclBoardCornersAsPointsOfInterest) {
  RESECTAR_REQUIRE_SHARED(dir, "ucl-stereo-lap-calib");
  const test::UclFrame1095 ucl = test::LoadUclFrame1095(dir);
  const io::Calibration& calibration = ucl.calibration;
  const cv::Mat& left = ucl.left;
  const cv::Mat& right = ucl.right;
  ASSERT_FALSE(left.empty());
  ASSERT_FALSE(right.empty());
  const auto& l = ucl.left_corners;
  const auto& r = ucl.right_corners;
  ASSERT_EQ(l.size(), 140u);
  ASSERT_EQ(r.size(), 140u);
  std::vector<double> px, mm, dz, dx, dy;
  for (int row : {2, 5, 8})
    for (int col : {3, 7, 10}) {
      const int i = row * 14 + col;  // 14 × 10 inner corners
      StereoRoiOptions o;
      o.z_min_mm = 50;
      const StereoRoiTracker t(calibration, left, right, l[i], o);
      double gap = 0;
      const Eigen::Vector3d truth = t.Triangulate(l[i], r[i], &gap);
      const StereoRoiFrame& f = t.reference();
      px.push_back((f.poi_right_px - r[i]).norm());
      dx.push_back(f.poi_right_px.x() - r[i].x());
      dy.push_back(f.poi_right_px.y() - r[i].y());
      mm.push_back((f.poi_mm - truth).norm());
      dz.push_back(std::abs(f.poi_mm.z() - truth.z()));
    }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  std::printf("UCL board, 9 corners as points of interest: right-eye position off the detected corner median %.3f px "
              "(max %.3f); 3D off the corners' triangulation median %.3f mm (max %.3f), depth median %.3f mm\n",
              median(px), *std::max_element(px.begin(), px.end()), median(mm), *std::max_element(mm.begin(), mm.end()),
              median(dz));
  std::printf("  right-eye offset median dx %.3f px, dy %.3f px\n", median(dx), median(dy));
  // Measured 0.53 px (0.50 of it along the rows, the same sign at every corner) and 0.70 mm: the
  // region match and the corner detections disagree on this rig's disparity by half a pixel, as
  // the dense matchers do (stereo_depth_test: their disparity at the corners is 0.2–0.4 px off
  // the corners' own). The synthetic heartbeat test holds the 0.5 mm target.
  EXPECT_LT(median(px), 0.75);
  EXPECT_LT(*std::max_element(px.begin(), px.end()), 1.5);
  EXPECT_LT(std::abs(median(dy)), 0.3) << "across the rows the match agrees with the detections";
  EXPECT_LT(median(mm), 1.0);
}

}  // namespace
}  // namespace resectar::track
