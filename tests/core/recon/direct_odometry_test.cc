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
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/rgbd.hpp>

#include "core/eval/metrics.h"
#include "core/io/calibration.h"
#include "core/phantom/stereo_scene.h"
#include "core/recon/direct_odometry.h"
#include "core/recon/stereo_depth.h"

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


// Issue 18 item 4 asks for OpenCV's rgbd::RgbdOdometry or our Gauss–Newton, whichever does
// better, measured on the same input: the 36- and 9-frame sweeps, each frame's depth from the
// same stereo module (undistorted with the image, so OpenCV's pinhole model holds), OpenCV's
// odometries frame to frame from the constant-velocity guess (photometric, ICP, and both), depth
// range 15–250 mm and up to 30 mm / 15° per frame. Ours must be ahead of each.
TEST(DirectOdometry, AheadOfOpenCvsRgbdOdometries) {
  for (const int n : {36, 9}) {
    std::vector<Eigen::Isometry3d> truth;
    std::vector<double> times;
    std::vector<std::vector<Eigen::Isometry3d>> estimates(3);
    std::vector<int> failures(3, 0);
    std::vector<cv::Ptr<cv::rgbd::Odometry>> odometries;
    std::vector<cv::Mat> last_rt(3, cv::Mat::eye(4, 4, CV_64F));
    std::vector<Eigen::Isometry3d> pose(3, Eigen::Isometry3d::Identity());
    cv::Mat map1, map2, previous_gray, previous_depth;
    std::unique_ptr<StereoRectifier> rectifier;
    for (int i = 0; i < n; ++i) {
      phantom::StereoSceneOptions so;
      so.seed = 1;
      so.left_from_default = SweepPose(i, n);
      const phantom::StereoScene scene = phantom::RenderStereoScene(so);
      const cv::Mat K = io::CameraMatrix(scene.calibration.left), D = io::DistortionRow(scene.calibration.left);
      if (!rectifier) {
        rectifier = std::make_unique<StereoRectifier>(scene.calibration, scene.left.size(), 288);
        cv::initUndistortRectifyMap(K, D, cv::Mat(), K, scene.left.size(), CV_32FC1, map1, map2);
        // mm, not OpenCV's metres: depth 15–250 mm, correspondences within 10 mm in depth.
        const float z_min = 15, z_max = 250, dz = 10;
        auto limit = [](auto o) {
          o->setMaxTranslation(30.0);
          o->setMaxRotation(15.0);
          return o;
        };
        odometries.push_back(limit(cv::rgbd::RgbdOdometry::create(K, z_min, z_max, dz)));
        odometries.push_back(limit(cv::rgbd::ICPOdometry::create(K, z_min, z_max, dz)));
        odometries.push_back(limit(cv::rgbd::RgbdICPOdometry::create(K, z_min, z_max, dz)));
      }
      const StereoDepthResult d = ComputeStereoDepth(scene.left, scene.right, *rectifier, cv::Mat(), StereoDepthOptions());
      cv::Mat gray, undistorted, depth;
      cv::cvtColor(scene.left, gray, cv::COLOR_BGR2GRAY);
      cv::remap(gray, undistorted, map1, map2, cv::INTER_LINEAR);
      cv::remap(d.depth, depth, map1, map2, cv::INTER_NEAREST);
      depth.setTo(std::numeric_limits<float>::quiet_NaN(), depth <= 0);
      truth.push_back(so.left_from_default * SweepPose(0, n).inverse());
      times.push_back(i / 15.0);
      for (int k = 0; k < 3; ++k) {
        if (i > 0) {
          cv::Mat rt;
          // Rt maps the source frame's points into the destination's: current_from_previous.
          if (odometries[k]->compute(previous_gray, previous_depth, cv::Mat(), undistorted, depth, cv::Mat(), rt, last_rt[k])) {
            last_rt[k] = rt;
          } else {
            ++failures[k];  // keeps the constant-velocity guess, as ours keeps its prediction
          }
          Eigen::Matrix4d m;
          for (int r = 0; r < 4; ++r)
            for (int c = 0; c < 4; ++c) m(r, c) = last_rt[k].at<double>(r, c);
          pose[k] = Eigen::Isometry3d(m) * pose[k];
        }
        estimates[k].push_back(pose[k]);
      }
      previous_gray = undistorted;
      previous_depth = depth;
    }
    const SweepResult ours = Sweep(n, 1);
    std::cout << "[odometry, " << n << "-frame sweep] ours APE mean " << ours.te.ape_mean_mm << " mm (max "
              << ours.te.ape_max_mm << ")";
    const char* names[] = {"RgbdOdometry", "ICPOdometry", "RgbdICPOdometry"};
    for (int k = 0; k < 3; ++k) {
      const eval::metrics::TrajectoryError te = eval::metrics::CompareTrajectories(estimates[k], truth, times, false);
      std::cout << " | " << names[k] << " " << te.ape_mean_mm << " mm (max " << te.ape_max_mm << ", " << failures[k]
                << " failed)";
      EXPECT_LT(ours.te.ape_mean_mm, te.ape_mean_mm) << names[k] << ", " << n << " frames";
    }
    std::cout << "\n";
  }
}

}  // namespace
}  // namespace resectar::recon
