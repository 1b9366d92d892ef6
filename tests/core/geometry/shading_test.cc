#include <cmath>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "core/geometry/rasterizer.h"
#include "core/geometry/shading.h"
#include "core/geometry/shapes.h"

namespace resectar::geometry {
namespace {

PinholeCamera Camera() {
  PinholeCamera c;
  c.width = 320;
  c.height = 240;
  c.fx = c.fy = 300.0;
  c.cx = 159.5;
  c.cy = 119.5;
  return c;
}

TEST(Shading, LightAtTheCameraPeaksWhereTheSurfaceFacesIt) {
  const PinholeCamera cam = Camera();
  const TriMesh sphere = MakeIcosphere(4, 15.0);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(20, 10, 100);
  RenderBuffers b;
  Rasterize(sphere, pose, cam, &b);
  const cv::Mat background(cam.height, cam.width, CV_8UC3, cv::Scalar(10, 20, 30));
  const cv::Mat img = ShadeImage(sphere, pose, cam, b,
                                 [](int, const Eigen::Vector3d&, const Eigen::Vector3d&) { return Eigen::Vector3f(0.8f, 0.4f, 0.3f); },
                                 ShadingOptions(), background);
  cv::Mat gray;
  cv::cvtColor(img, gray, cv::COLOR_BGR2GRAY);
  cv::Point peak;
  cv::minMaxLoc(gray, nullptr, nullptr, nullptr, &peak);
  // The surface point nearest the camera faces it; its image is the highlight.
  const Eigen::Vector3d c = pose.translation();
  const Eigen::Vector2d expected = cam.Project(c - 15.0 * c.normalized());
  EXPECT_LT((Eigen::Vector2d(peak.x, peak.y) - expected).norm(), 3.0);
  // Grazing light at the silhouette: much darker than the highlight.
  double rim = 0;
  const auto boundary = SilhouetteBoundary(b);
  for (const auto& p : boundary) rim += gray.at<unsigned char>(p.y(), p.x());
  rim /= boundary.size();
  EXPECT_LT(rim, 0.5 * gray.at<unsigned char>(peak));
  // Red albedo stays red; the background is untouched.
  const cv::Vec3b centre = img.at<cv::Vec3b>(static_cast<int>(expected.y()) + 6, static_cast<int>(expected.x()) + 6);
  EXPECT_GT(centre[2], centre[0]);
  EXPECT_EQ(img.at<cv::Vec3b>(0, 0), cv::Vec3b(10, 20, 30));
}

TEST(Shading, LensDistortionMovesPointsLikeOpenCvProjects) {
  const PinholeCamera cam = Camera();
  Eigen::Matrix3d K;
  K << cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1;
  Eigen::VectorXd dist(5);
  dist << -0.25, 0.08, 0.001, -0.001, 0.0;
  // A bright dot at an off-centre pixel of the pinhole image.
  cv::Mat pinhole(cam.height, cam.width, CV_8UC3, cv::Scalar(0, 0, 0));
  const cv::Point2d dot(260.0, 40.0);
  cv::circle(pinhole, cv::Point(260, 40), 2, cv::Scalar(255, 255, 255), cv::FILLED);
  const cv::Mat distorted = ApplyLensDistortion(pinhole, K, dist);
  cv::Mat gray;
  cv::cvtColor(distorted, gray, cv::COLOR_BGR2GRAY);
  const cv::Moments m = cv::moments(gray);
  ASSERT_GT(m.m00, 0);
  const cv::Point2d found(m.m10 / m.m00, m.m01 / m.m00);
  // Where OpenCV's model sends the ray of that pinhole pixel.
  std::vector<cv::Point3d> ray = {{(dot.x - cam.cx) / cam.fx, (dot.y - cam.cy) / cam.fy, 1.0}};
  std::vector<cv::Point2d> projected;
  cv::Mat Kcv, dcv;
  cv::eigen2cv(K, Kcv);
  cv::eigen2cv(Eigen::MatrixXd(dist.transpose()), dcv);
  cv::projectPoints(ray, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), Kcv, dcv, projected);
  EXPECT_LT(cv::norm(found - projected[0]), 0.5);
  EXPECT_GT(cv::norm(found - dot), 3.0);  // the distortion moved it noticeably
}

}  // namespace
}  // namespace resectar::geometry
