// Initialisation and contour snapping: exact correspondences recover the true pose and scale;
// inconsistent or non-overlapping input is refused; strokes snap to the true edge.
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/base/error.h"
#include "core/geometry/shapes.h"
#include "core/reg/contours.h"
#include "core/reg/correspondences.h"
#include "core/reg/init.h"

namespace resectar::reg {
namespace {

Eigen::Matrix3d Laparoscope() {
  Eigen::Matrix3d K;
  K << 914, 0, 642.7, 0, 914, 357.4, 0, 0, 1;
  return K;
}

struct Scene {
  geometry::TriMesh organ = geometry::MakeKidneyBean({55.0, 30.0, 22.5}, 4);
  Eigen::Isometry3d camera_from_model = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d camera1_from_world = Eigen::Isometry3d::Identity();
  double s = 14.0;  // mm per SfM unit
  Scene() {
    camera_from_model.linear() = (Eigen::AngleAxisd(0.5, Eigen::Vector3d(1, 0.3, 0.1).normalized())).toRotationMatrix();
    camera_from_model.translation() = Eigen::Vector3d(4, -3, 125);
    camera1_from_world.linear() = Eigen::AngleAxisd(-1.1, Eigen::Vector3d(0.2, 1, 0.4).normalized()).toRotationMatrix();
    camera1_from_world.translation() = Eigen::Vector3d(0.3, -0.2, 6.0);
  }
  Eigen::Vector2d Pixel(const Eigen::Vector3d& model) const {
    const Eigen::Vector3d h = Laparoscope() * (camera_from_model * model);
    return h.hnormalized();
  }
  // The organ as an SfM cloud: camera 1 coordinates / s, then into the world.
  io::PointCloud Cloud() const {
    io::PointCloud c;
    c.points.resize(organ.V.rows(), 3);
    c.normals.resize(organ.V.rows(), 3);
    const Eigen::MatrixX3d n = geometry::VertexNormals(organ);
    const Eigen::Matrix3d world_from_model = camera1_from_world.linear().transpose() * camera_from_model.linear();
    for (Eigen::Index i = 0; i < organ.V.rows(); ++i) {
      const Eigen::Vector3d q = (camera_from_model * Eigen::Vector3d(organ.V.row(i).transpose())) / s;
      c.points.row(i) = (camera1_from_world.inverse() * q).transpose();
      c.normals.row(i) = (world_from_model * Eigen::Vector3d(n.row(i).transpose())).transpose();
    }
    return c;
  }
  io::InitAnnotations Pairs(const std::vector<int>& vertices) const {
    io::InitAnnotations a;
    a.frame = 0;
    for (int v : vertices) {
      const Eigen::Vector3d X = organ.V.row(v).transpose();
      a.pairs.push_back({X, Pixel(X), ""});
    }
    return a;
  }
};

TEST(Initialise, ExactCorrespondencesRecoverThePoseAndTheScale) {
  const Scene scene;
  const io::InitAnnotations pairs = scene.Pairs({10, 400, 900, 1500, 2100, 2500});
  const InitResult r = Initialise(pairs, scene.organ, scene.Cloud(), scene.camera1_from_world, Laparoscope(), 1280, 720);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_LT(r.reprojection_rms_px, 1e-6);
  EXPECT_LT(Eigen::AngleAxisd(r.camera_from_model.linear().transpose() * scene.camera_from_model.linear()).angle(), 1e-8);
  EXPECT_LT((r.camera_from_model.translation() - scene.camera_from_model.translation()).norm(), 1e-6);
  EXPECT_NEAR(r.scale, scene.s, 0.01 * scene.s) << r.message;  // 1 %: the cloud is the mesh's vertices
  EXPECT_GE(r.scale_points, 100);
  // M is rigid and maps model points onto the scaled cloud.
  EXPECT_NEAR(r.scaledworld_from_model.linear().determinant(), 1.0, 1e-9);
  const io::PointCloud cloud = scene.Cloud();
  for (int v : {0, 777, 1999}) {
    const Eigen::Vector3d mapped = r.scaledworld_from_model * Eigen::Vector3d(scene.organ.V.row(v).transpose());
    EXPECT_LT((mapped - r.scale * Eigen::Vector3d(cloud.points.row(v).transpose())).norm(), 0.02 * 125);
  }
}

TEST(Initialise, NoisyCorrespondencesStayClose) {
  const Scene scene;
  io::InitAnnotations pairs = scene.Pairs({10, 400, 900, 1500, 2100, 2500});
  double sign = 1;
  for (auto& p : pairs.pairs) p.pixel += Eigen::Vector2d(2.0 * sign, -1.5 * sign), sign = -sign;
  const InitResult r = SolveInitialPose(pairs, Laparoscope());
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_LT((r.camera_from_model.translation() - scene.camera_from_model.translation()).norm(), 5.0);  // [mm]
}

TEST(Initialise, RefusesTooFewInconsistentOrNonOverlappingInput) {
  const Scene scene;
  io::InitAnnotations three = scene.Pairs({10, 400, 900});
  EXPECT_THROW(SolveInitialPose(three, Laparoscope()), base::InputError);
  // Pixels swapped between points: no pose fits them.
  io::InitAnnotations swapped = scene.Pairs({10, 400, 900, 1500, 2100, 2500});
  std::swap(swapped.pairs[0].pixel, swapped.pairs[3].pixel);
  std::swap(swapped.pairs[1].pixel, swapped.pairs[4].pixel);
  const InitResult bad = SolveInitialPose(swapped, Laparoscope());
  EXPECT_FALSE(bad.ok);
  EXPECT_FALSE(bad.message.empty());
  // The cloud somewhere else entirely.
  io::PointCloud far = scene.Cloud();
  far.points.col(0).array() += 1000.0;
  const InitResult none = Initialise(scene.Pairs({10, 400, 900, 1500, 2100, 2500}), scene.organ, far,
                                     scene.camera1_from_world, Laparoscope(), 1280, 720);
  EXPECT_FALSE(none.ok);
  EXPECT_NE(none.message.find("do not overlap"), std::string::npos) << none.message;
}

TEST(SnapStroke, RoughStrokeSnapsToTheEdge) {
  // A dark disk of radius 100 px on a bright background; the stroke runs 4 px outside it with
  // a wobble, over a quarter of the circle.
  cv::Mat img(400, 400, CV_8UC3, cv::Scalar(200, 200, 200));
  cv::circle(img, cv::Point(200, 200), 100, cv::Scalar(60, 40, 120), cv::FILLED, cv::LINE_AA);
  io::Polyline2d stroke;
  for (int k = 0; k <= 40; ++k) {
    const double a = M_PI / 2 * k / 40.0, r = 104 + 2.0 * std::sin(k * 0.9);
    stroke.emplace_back(200 + r * std::cos(a), 200 + r * std::sin(a));
  }
  const io::Polyline2d fragment = SnapStroke(img, stroke);
  ASSERT_GT(fragment.size(), 100u);
  for (const auto& p : fragment) EXPECT_NEAR((p - Eigen::Vector2d(200, 200)).norm(), 100.0, 1.5);
  // In the stroke's direction: it starts near the stroke's start.
  EXPECT_LT((fragment.front() - stroke.front()).norm(), 8.0);
  EXPECT_LT((fragment.back() - stroke.back()).norm(), 8.0);
}

TEST(MatchContours, ContourPixelsMeetTheNearestSilhouetteAndTheSurfaceUnderIt) {
  // A sphere of radius 20 mm at 100 mm: its silhouette is a circle of about 914 · 20 / 98 px.
  const geometry::TriMesh sphere = geometry::MakeIcosphere(5, 20.0);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(0, 0, 100);
  geometry::PinholeCamera cam;
  cam.width = 640;
  cam.height = 480;
  cam.fx = cam.fy = 914;
  cam.cx = 319.5;
  cam.cy = 239.5;
  const double radius = 914 * 20 / std::sqrt(100.0 * 100.0 - 20.0 * 20.0);
  io::Polyline2d fragment;
  for (int k = 0; k < 30; ++k) {
    const double a = 0.1 * k;
    fragment.emplace_back(319.5 + (radius + 5) * std::cos(a), 239.5 + (radius + 5) * std::sin(a));
  }
  const std::vector<ContourMatch> m = MatchContours(sphere, T, cam, {fragment});
  ASSERT_EQ(m.size(), fragment.size());
  for (const ContourMatch& c : m) {
    EXPECT_NEAR(c.distance_px, 5.0, 1.5);
    ASSERT_GE(c.face, 0);
    // The surface point under the silhouette pixel projects onto that pixel.
    Eigen::Vector3d p = Eigen::Vector3d::Zero();
    for (int k = 0; k < 3; ++k) p += c.bary[k] * sphere.V.row(sphere.F(c.face, k)).transpose();
    const Eigen::Vector2d px = cam.Project(T * p);
    EXPECT_LT((px - c.silhouette.cast<double>()).norm(), 0.75);
  }
  // Far from the silhouette: left out.
  EXPECT_TRUE(MatchContours(sphere, T, cam, {{Eigen::Vector2d(5, 5), Eigen::Vector2d(8, 5)}}, 40.0).empty());
}

}  // namespace
}  // namespace resectar::reg
