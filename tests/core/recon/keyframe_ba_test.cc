// The keyframe bundle adjustment (recon/keyframe_ba.h) on a synthetic survey with known poses:
// a camera sweeps over a textured surface and comes back, the chain's poses drift by a random
// walk, each keyframe's features carry stereo-like depth noise and 0.3 px pixel noise.
#include "core/recon/keyframe_ba.h"

#include <random>

#include <gtest/gtest.h>

namespace resectar::recon {
namespace {

constexpr double kFx = 400, kFy = 400, kCx = 320, kCy = 180;
const cv::Size kSize(640, 360);

Eigen::Isometry3d LookAt(const Eigen::Vector3d& centre, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d world_from_cam;
  world_from_cam << x, y, z;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = world_from_cam.transpose();
  T.translation() = -world_from_cam.transpose() * centre;
  return T;
}

struct Survey {
  std::vector<Eigen::Isometry3d> truth;
  std::vector<BaKeyframe> keyframes;  // chain poses with drift
};

// 1500 surface points on a gently curved 200 × 120 mm patch at z ≈ 0; the camera 90 mm above,
// out along x and back along a parallel line, looking at the patch. Each world point has its own
// descriptor; a keyframe sees it with 3 of 256 bits flipped.
Survey MakeSurvey(int keyframes, double drift_mm, double drift_deg, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(-100, 100), uy(-60, 60);
  std::normal_distribution<double> g(0, 1);
  std::vector<Eigen::Vector3d> world;
  std::vector<cv::Mat> desc;
  for (int i = 0; i < 1500; ++i) {
    const double x = ux(rng), y = uy(rng);
    world.emplace_back(x, y, 5 * std::sin(x / 30) * std::cos(y / 25));
    cv::Mat d(1, 32, CV_8U);
    cv::randu(d, 0, 256);
    desc.push_back(d);
  }
  Survey s;
  Eigen::Isometry3d drift = Eigen::Isometry3d::Identity();
  for (int k = 0; k < keyframes; ++k) {
    const double a = static_cast<double>(k) / (keyframes - 1);  // 0 … 1: out, then back
    const double x = a < 0.5 ? -60 + 240 * a : 60 - 240 * (a - 0.5);
    const double y = a < 0.5 ? -10 : 10;
    const Eigen::Vector3d centre(x, y, -90);
    const Eigen::Isometry3d T = LookAt(centre, Eigen::Vector3d(x * 0.8, y, 0));
    s.truth.push_back(T);
    if (k > 0) {  // the chain's error: a random walk in the camera frame
      Eigen::Isometry3d step = Eigen::Isometry3d::Identity();
      step.linear() = Eigen::AngleAxisd(drift_deg * M_PI / 180 * g(rng), Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized()).toRotationMatrix();
      step.translation() = drift_mm * Eigen::Vector3d(g(rng), g(rng), g(rng));
      drift = step * drift;
    }
    BaKeyframe b;
    b.camera_from_world = drift * T;
    b.median_depth = 90;
    std::vector<cv::Mat> rows;
    for (std::size_t i = 0; i < world.size(); ++i) {
      const Eigen::Vector3d q = T * world[i];
      const double u = kFx * q.x() / q.z() + kCx, v = kFy * q.y() / q.z() + kCy;
      if (q.z() <= 0 || u < 5 || v < 5 || u > kSize.width - 5 || v > kSize.height - 5) continue;
      if (rng() % 3 == 0) continue;  // not detected in this keyframe
      const double un = u + 0.3 * g(rng), vn = v + 0.3 * g(rng);
      const double Z = q.z() * (1 + 0.002 * g(rng));  // stereo depth: 0.2 % noise
      b.points.emplace_back(static_cast<float>((un - kCx) * Z / kFx), static_cast<float>((vn - kCy) * Z / kFy), static_cast<float>(Z));
      b.pixels.emplace_back(static_cast<float>(un), static_cast<float>(vn));
      cv::Mat d = desc[i].clone();
      for (int f = 0; f < 3; ++f) d.at<unsigned char>(rng() % 32) ^= static_cast<unsigned char>(1u << (rng() % 8));
      rows.push_back(d);
    }
    cv::vconcat(rows, b.descriptors);
    s.keyframes.push_back(std::move(b));
  }
  return s;
}

// Mean camera-centre error [mm] of `poses` against the truth (the first keyframe is the common
// origin, as the odometry's world is).
double MeanCentreError(const std::vector<Eigen::Isometry3d>& poses, const std::vector<Eigen::Isometry3d>& truth) {
  const Eigen::Isometry3d to_truth = truth[0].inverse() * poses[0];
  double sum = 0;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    sum += (to_truth * poses[k].inverse().translation() - truth[k].inverse().translation()).norm();
  }
  return sum / poses.size();
}

TEST(KeyframeBa, ClosesTheLoopOfADriftingSurvey) {
  const Survey s = MakeSurvey(40, 0.4, 0.3, 7);
  std::vector<Eigen::Isometry3d> chain;
  for (const auto& k : s.keyframes) chain.push_back(k.camera_from_world);
  const double before = MeanCentreError(chain, s.truth);
  const KeyframeBaResult r = AdjustKeyframes(s.keyframes, kFx, kFy, kCx, kCy, kSize);
  ASSERT_TRUE(r.adjusted) << r.message;
  const double after = MeanCentreError(r.camera_from_world, s.truth);
  std::cout << "[keyframe BA] centre error mean " << before << " -> " << after << " mm; " << r.message << ", rms "
            << r.rms_before_px << " -> " << r.rms_after_px << " px\n";
  EXPECT_GT(before, 2.0);  // the drift is real
  EXPECT_LT(after, 0.3);   // 0.3 px and 0.2 % depth noise: tenths of a millimetre
  EXPECT_GT(r.loop_pairs, 10);  // the way back matched the way out
  EXPECT_LT(r.rms_after_px, 0.8);  // 0.3 px on both sides and the depth noise: about 0.65
}

TEST(KeyframeBa, LeavesExactPosesWhereTheyAre) {
  const Survey s = MakeSurvey(12, 0.0, 0.0, 3);
  const KeyframeBaResult r = AdjustKeyframes(s.keyframes, kFx, kFy, kCx, kCy, kSize);
  ASSERT_TRUE(r.adjusted) << r.message;
  EXPECT_LT(MeanCentreError(r.camera_from_world, s.truth), 0.1);
}

TEST(KeyframeBa, SaysWhyWithoutAPair) {
  Survey s = MakeSurvey(3, 0.0, 0.0, 5);
  for (auto& k : s.keyframes) cv::randu(k.descriptors, 0, 256);  // nothing matches
  const KeyframeBaResult r = AdjustKeyframes(s.keyframes, kFx, kFy, kCx, kCy, kSize);
  EXPECT_FALSE(r.adjusted);
  EXPECT_EQ(r.message, "no keyframe pair verified");
  ASSERT_EQ(r.camera_from_world.size(), 3u);
  EXPECT_TRUE(r.camera_from_world[1].isApprox(s.keyframes[1].camera_from_world));
}

}  // namespace
}  // namespace resectar::recon
