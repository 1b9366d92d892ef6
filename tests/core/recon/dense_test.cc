// Depth from a pair of posed views against the phantom's rendered truth depth, and the cloud
// crop. The phantom is small (640×360) so that the test is quick.
#include <cmath>
#include <fstream>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/geometry/rasterizer.h"
#include "core/io/calibration.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/video.h"
#include "core/phantom/phantom.h"
#include "core/recon/crop.h"
#include "core/recon/dense.h"
#include "tests/test_util.h"

namespace resectar::recon {
namespace {

namespace fs = std::filesystem;

struct Fixture {
  test::TempDir dir;
  io::Calibration calibration;
  std::vector<io::PoseRow> poses;
  geometry::TriMesh organ;
  fs::path video;
  Fixture() {
    phantom::PhantomOptions o;
    o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
    o.width = 640;
    o.height = 360;
    o.exploration_s = 12;
    o.live_s = 2;
    o.fps = 15;
    phantom::GeneratePhantom(dir / "case", o);
    calibration = io::ReadCalibration(dir / "case" / "calibration" / "camera.yml");
    poses = io::ReadPoseCsv(dir / "case" / "ground_truth" / "exploration_camera_from_scene.csv");
    organ = io::ReadMesh(dir / "case" / "ground_truth" / "organ.vtp").mesh;
    video = dir / "case" / "video" / "exploration.avi";
  }
  cv::Mat Undistorted(int frame) const {
    io::VideoReader v = io::VideoReader::OpenFile(video);
    v.Seek(frame);
    cv::Mat img, out;
    v.Read(&img);
    cv::Mat K(3, 3, CV_64F), D(1, 5, CV_64F);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) K.at<double>(r, c) = calibration.left.K(r, c);
    for (int i = 0; i < 5; ++i) D.at<double>(0, i) = calibration.left.distortion[i];
    cv::undistort(img, out, K, D, K);
    return out;
  }
};

TEST(DepthFromPair, MatchesTheRenderedTruthDepth) {
  Fixture f;
  const int a = 0;
  std::vector<Eigen::Isometry3d> candidates;
  for (int k = 1; k <= 40; ++k) candidates.push_back(f.poses[k].camera_from_scene);
  DenseOptions o;
  o.image_scale = 1.0;
  const int b = 1 + ChoosePartner(f.poses[a].camera_from_scene, 110.0, candidates, o);
  ASSERT_GE(b, 1);
  const Eigen::Isometry3d b_from_a = f.poses[b].camera_from_scene * f.poses[a].camera_from_scene.inverse();
  const DepthMap map = DepthFromPair(f.Undistorted(a), f.calibration.left.K, f.Undistorted(b), f.calibration.left.K,
                                     b_from_a, 50.0, 250.0, o);
  ASSERT_GT(map.points.size(), 10000u);
  // Points on the organ: compare with the truth depth rendered at the same pixel.
  geometry::RenderBuffers truth;
  geometry::Rasterize(f.organ, f.poses[a].camera_from_scene, io::ToPinhole(f.calibration.left), &truth);
  std::vector<double> rel;
  for (std::size_t i = 0; i < map.points.size(); ++i) {
    const Eigen::Vector3d& p = map.points[i];  // camera A frame
    const Eigen::Vector3d h = f.calibration.left.K * p;
    const int x = static_cast<int>(std::lround(h.x() / h.z())), y = static_cast<int>(std::lround(h.y() / h.z()));
    if (x < 0 || y < 0 || x >= truth.width || y >= truth.height || !truth.covered(x, y)) continue;
    rel.push_back(std::abs(p.z() - truth.depth[truth.index(x, y)]) / truth.depth[truth.index(x, y)]);
  }
  ASSERT_GT(rel.size(), 5000u);
  std::sort(rel.begin(), rel.end());
  // Single pair, before the cross-view consistency filter: median depth error below 1 % (about
  // 1 mm at this distance); gross mismatches (weakly textured patches) are left to the filter.
  EXPECT_LT(rel[rel.size() / 2], 0.01);
}

Eigen::Matrix3d ReadMatrix3(const fs::path& path) {
  std::ifstream in(path);
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) in >> m(r, c);
  return m;
}

// Real stereo images of a silicone heart (no depth truth): the share of the mask with a valid
// depth and the left-right consistency (left depths confirmed by the right view's own map).
TEST(DepthFromPair, HamlynHeartPhantomStereoFrame) {
  RESECTAR_REQUIRE_SHARED(dir, "hamlyn-heart-stereo");
  const cv::Mat left = cv::imread((dir / "f7_dynamic_deint_L_0100.png").string());
  const cv::Mat right = cv::imread((dir / "f7_dynamic_deint_R_0100.png").string());
  const cv::Mat mask = cv::imread((dir / "f7_dynamic_deint_mask_0100.png").string(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(left.empty() || right.empty() || mask.empty());
  const Eigen::Matrix3d Kl = ReadMatrix3(dir / "calib.left.intrinsic.txt"), Kr = ReadMatrix3(dir / "calib.right.intrinsic.txt");
  Eigen::Matrix4d l2r;
  std::ifstream in(dir / "calib.l2r.4x4");
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) in >> l2r(r, c);
  const Eigen::Isometry3d right_from_left(l2r);
  DenseOptions o;
  o.image_scale = 1.0;
  // The heart is some 40-150 mm from the scope.
  const DepthMap l = DepthFromPair(left, Kl, right, Kr, right_from_left, 30.0, 200.0, o);
  const DepthMap r = DepthFromPair(right, Kr, left, Kl, right_from_left.inverse(), 30.0, 200.0, o);
  int in_mask = 0, valid = 0, checked = 0, consistent = 0;
  for (int y = 0; y < mask.rows; ++y)
    for (int x = 0; x < mask.cols; ++x) {
      if (!mask.at<unsigned char>(y, x)) continue;
      ++in_mask;
      const float z = l.depth.at<float>(y, x);
      if (z <= 0) continue;
      ++valid;
      // The point seen from the right camera, against the right view's own depth.
      const Eigen::Vector3d p = Kl.inverse() * Eigen::Vector3d(x, y, 1.0) * z;
      const Eigen::Vector3d q = right_from_left * p;
      const Eigen::Vector3d h = Kr * q;
      const int u = static_cast<int>(std::lround(h.x() / h.z())), v = static_cast<int>(std::lround(h.y() / h.z()));
      if (u < 0 || v < 0 || u >= r.depth.cols || v >= r.depth.rows || r.depth.at<float>(v, u) <= 0) continue;
      ++checked;
      consistent += std::abs(r.depth.at<float>(v, u) - q.z()) < 0.01 * q.z();
    }
  ASSERT_GT(in_mask, 1000);
  const double valid_share = static_cast<double>(valid) / in_mask;
  const double lr = checked ? static_cast<double>(consistent) / checked : 0.0;
  RecordProperty("valid_share_in_mask", std::to_string(valid_share));
  RecordProperty("left_right_consistency", std::to_string(lr));
  std::cout << "Hamlyn heart: valid depth in mask " << valid_share << ", left-right consistent " << lr << std::endl;
  EXPECT_GT(valid_share, 0.5);
  EXPECT_GT(lr, 0.9);  // depths agreeing within 1 % (about 0.8 mm at 80 mm)
}

TEST(CropCloud, KeepsPointsInsideEveryLassoThatSeesThem) {
  io::PointCloud cloud;
  cloud.points.resize(4, 3);
  cloud.points << 0, 0, 100,  // centre of the image
      30, 0, 100,             // right, outside the lasso
      0, 0, -100,             // behind the camera: never seen
      0, 2, 100;              // near the centre
  CropView v;
  v.frame = 7;
  v.width = 640;
  v.height = 360;
  v.K << 500, 0, 319.5, 0, 500, 179.5, 0, 0, 1;
  io::CropAnnotations crop;
  crop.lassos.push_back({7, {{250, 100}, {400, 100}, {400, 260}, {250, 260}}});
  const io::PointCloud kept = CropCloud(cloud, crop, {v});
  ASSERT_EQ(kept.size(), 2);
  EXPECT_EQ(kept.points(0, 1), 0);
  EXPECT_EQ(kept.points(1, 1), 2);
  crop.lassos[0].frame = 8;
  EXPECT_THROW(CropCloud(cloud, crop, {v}), base::InputError);
}

}  // namespace
}  // namespace resectar::recon
