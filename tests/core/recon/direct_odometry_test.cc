// Binocular direct odometry (issue 18 item 4) on rendered stereo views with known poses (the
// tissue sheet of phantom/stereo_scene.h at 640×360, with its noise, sheen and vignetting).
//
#include <algorithm>
#include <cmath>
#include <iostream>
#include <memory>
#include <utility>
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

struct SweepResult {
  eval::metrics::TrajectoryError te;
  int keyframes = 0, lost = 0;
  double ms = 0;
};

// The sweep in n frames over the sheet of texture seed `seed`.
SweepResult Sweep(int n, std::uint32_t seed, const DirectOdometryOptions& options = {}, double* worst_orthonormality = nullptr) {
  std::vector<Eigen::Isometry3d> truth, estimate;
  std::vector<double> times;
  std::unique_ptr<DirectOdometry> odometry;
  SweepResult r;
  for (int i = 0; i < n; ++i) {
    phantom::StereoSceneOptions so;
    so.seed = seed;
    so.left_from_default = SweepPose(i, n);
    const phantom::StereoScene scene = phantom::RenderStereoScene(so);
    if (!odometry) odometry = std::make_unique<DirectOdometry>(scene.calibration, scene.left.size(), options);
    const OdometryFrame f = odometry->Track(scene.left, scene.right);
    if (worst_orthonormality) {
      const Eigen::Matrix3d R = f.camera_from_world.linear();
      *worst_orthonormality = std::max(*worst_orthonormality, (R.transpose() * R - Eigen::Matrix3d::Identity()).norm());
    }
    truth.push_back(so.left_from_default * SweepPose(0, n).inverse());  // world = the first camera
    estimate.push_back(f.camera_from_world);
    times.push_back(i / 15.0);
    r.keyframes += f.keyframe;
    r.lost += !f.tracked;
    r.ms += f.ms / n;
  }
  r.te = eval::metrics::CompareTrajectories(estimate, truth, times, false);
  return r;
}

// The whole 30 mm sweep with its turns (up to 8.6° about y and 4.6° about x), at 0.9 mm per
// frame and, on another texture, at 1.3 mm per frame: APE (rigid Umeyama) mean ≤ 0.6 mm, the
// seed's figure (002 §4). Before the second start (the last pose beside the constant-velocity
// prediction) one wrong alignment entered the velocity and the pitch ran away after 26 frames.
TEST(DirectOdometry, TracksARenderedStereoSweepWithinTheSeedsAccuracy) {
  for (const auto& [n, seed] : {std::pair<int, std::uint32_t>{36, 1}, {24, 2}}) {
    const SweepResult r = Sweep(n, seed);
    std::cout << "[direct odometry, " << n << " frames 640x360, texture " << seed << "] APE mean " << r.te.ape_mean_mm
              << " mm, rmse " << r.te.ape_rmse_mm << ", max " << r.te.ape_max_mm << " mm; RPE " << r.te.rpe_translation_mm_per_s
              << " mm/s, " << r.te.rpe_rotation_deg_per_s << " °/s; " << r.keyframes << " keyframes, " << r.lost << " lost; "
              << r.ms << " ms/frame\n";
    EXPECT_EQ(r.lost, 0);
    EXPECT_LE(r.te.ape_mean_mm, 0.6);
    EXPECT_LE(r.te.ape_max_mm, 1.5);
  }
}

// The same sweep in 9 frames (3.8 mm and up to 1.9° per frame, the default phantom's fastest
// sweeps in view of the organ): the feature start (ORB + PnP on the keyframe's stereo depth,
// and the check of the photometric pose against those features) against the photometric
// starts alone. And every pose stays a rotation: before the re-orthonormalisation the error
// of Rᵀ·R grew from 1e-15 to 1e-3 in 40 frames through the velocity's inverse.
TEST(DirectOdometry, AFastSweepWithAndWithoutTheFeatureStart) {
  DirectOdometryOptions photometric;
  photometric.feature_start = false;
  double worst = 0;
  const SweepResult with = Sweep(9, 1, {}, &worst);
  const SweepResult without = Sweep(9, 1, photometric);
  std::cout << "[direct odometry, 9 frames] with the feature start: APE mean " << with.te.ape_mean_mm << " mm, max "
            << with.te.ape_max_mm << ", " << with.lost << " lost; photometric alone: APE mean " << without.te.ape_mean_mm
            << " mm, max " << without.te.ape_max_mm << ", " << without.lost << " lost; worst |RᵀR − I| " << worst << "\n";
  EXPECT_EQ(with.lost, 0);
  EXPECT_LE(with.te.ape_mean_mm, 0.6);  // measured 0.08 mm (photometric alone 8.7 mm)
  EXPECT_LE(with.te.ape_mean_mm, without.te.ape_mean_mm + 0.05);
  EXPECT_LT(worst, 1e-9);
}

}  // namespace
}  // namespace resectar::recon
