// Binocular direct odometry (issue 18 item 4) on rendered stereo views with known poses (the
// tissue sheet of phantom/stereo_scene.h at 640×360, with its noise, sheen and vignetting).
//
// Not yet met (issue 18): over a whole 30 mm sweep with turns the pose diverges after about 26
// frames (pitch error 0.3° → 4° within three frames), whatever the keyframe spacing; the tests
// below hold what works: short moves and the first keyframe spans.
#include <cmath>
#include <iostream>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "core/eval/metrics.h"
#include "core/phantom/stereo_scene.h"
#include "core/recon/direct_odometry.h"

namespace resectar::recon {
namespace {

// Frame i's left camera relative to the default view: a 30 mm sweep with a turn and a dip.
Eigen::Isometry3d SweepPose(int i, int n) {
  const double s = static_cast<double>(i) / (n - 1);
  Eigen::Isometry3d default_from_left = Eigen::Isometry3d::Identity();
  default_from_left.translation() = Eigen::Vector3d(30.0 * s - 15.0, 6.0 * std::sin(M_PI * s), -8.0 * std::sin(M_PI * s));
  default_from_left.linear() = (Eigen::AngleAxisd(0.15 * (s - 0.5), Eigen::Vector3d::UnitY()) *
                                Eigen::AngleAxisd(0.08 * std::sin(2 * M_PI * s), Eigen::Vector3d::UnitX()))
                                   .toRotationMatrix();
  return default_from_left.inverse();  // left_from_default
}

// A sideways move of 1 and 3 mm from a keyframe (no new keyframe between): recovered to 2 % with
// the lighting normalised. Without the normalisation the vignetting alone biased it by 2.7 %.
TEST(DirectOdometry, RecoversASidewaysMoveFromTheKeyframe) {
  phantom::StereoSceneOptions so;
  const phantom::StereoScene first = phantom::RenderStereoScene(so);
  for (double mm : {1.0, 3.0}) {
    DirectOdometryOptions o;
    o.keyframe_motion = 10.0;  // no new keyframe
    DirectOdometry odometry(first.calibration, first.left.size(), o);
    odometry.Track(first.left, first.right);
    Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
    moved.translation().x() = mm;
    so.left_from_default = moved;
    const phantom::StereoScene second = phantom::RenderStereoScene(so);
    const OdometryFrame f = odometry.Track(second.left, second.right);
    const Eigen::Vector3d t = f.camera_from_world.translation();
    std::cout << "[direct odometry] " << mm << " mm sideways: estimated " << t.transpose() << " mm, "
              << Eigen::AngleAxisd(f.camera_from_world.linear()).angle() * 180 / M_PI << "°, rms " << f.rms << "\n";
    EXPECT_TRUE(f.tracked);
    EXPECT_NEAR(t.x(), mm, 0.02 * mm);
    EXPECT_LT(std::hypot(t.y(), t.z()), 0.05 * mm);
    EXPECT_LT(Eigen::AngleAxisd(f.camera_from_world.linear()).angle() * 180 / M_PI, 0.1);
  }
}

// The first 14 frames of the sweep (about 12 mm with a turn, three keyframes): APE ≤ 0.6 mm, the
// seed's figure (002 §4).
TEST(DirectOdometry, TracksTheFirstKeyframeSpansOfASweep) {
  const int n = 36, used = 14;
  std::vector<Eigen::Isometry3d> truth, estimate;
  std::vector<double> times;
  std::unique_ptr<DirectOdometry> odometry;
  int keyframes = 0, lost = 0;
  double ms = 0;
  for (int i = 0; i < used; ++i) {
    phantom::StereoSceneOptions so;
    so.left_from_default = SweepPose(i, n);
    const phantom::StereoScene scene = phantom::RenderStereoScene(so);
    if (!odometry) odometry = std::make_unique<DirectOdometry>(scene.calibration, scene.left.size());
    const OdometryFrame f = odometry->Track(scene.left, scene.right);
    truth.push_back(so.left_from_default * SweepPose(0, n).inverse());  // world = the first camera
    estimate.push_back(f.camera_from_world);
    times.push_back(i / 15.0);
    keyframes += f.keyframe;
    lost += !f.tracked;
    ms += f.ms;
  }
  const eval::metrics::TrajectoryError te = eval::metrics::CompareTrajectories(estimate, truth, times, false);
  std::cout << "[direct odometry, first " << used << " sweep frames] APE mean " << te.ape_mean_mm << " mm, max "
            << te.ape_max_mm << " mm; " << keyframes << " keyframes, " << lost << " lost; " << ms / used << " ms/frame\n";
  EXPECT_EQ(lost, 0);
  EXPECT_GE(keyframes, 2);
  EXPECT_LE(te.ape_mean_mm, 0.6);
  EXPECT_LE(te.ape_max_mm, 1.0);
}

}  // namespace
}  // namespace resectar::recon
