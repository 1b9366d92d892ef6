// The truth of a safety area on a phantom; see safety_truth.h.
#include "core/eval/safety_truth.h"

#include <stdexcept>

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/geometry/shading.h"

namespace resectar::eval {

SafetyTruth::SafetyTruth(const geometry::TriMesh& organ, const io::Calibration& calibration)
    : organ_(organ), calibration_(calibration), pinhole_(io::ToPinhole(calibration.left)) {
  lens_ = std::make_unique<geometry::LensDistortion>(calibration.left.K, calibration.left.distortion, calibration.left.width,
                                                     calibration.left.height);
}

void SafetyTruth::SetShape(const Eigen::MatrixX3d& vertices) {
  if (vertices.rows() != organ_.V.rows()) throw std::invalid_argument("SafetyTruth::SetShape: vertex count differs");
  organ_.V = vertices;
}

SafetyTruth::~SafetyTruth() = default;

namespace {

// Face centres seen from the camera: those drawn at their own pixel (the face id there, or a
// depth within 0.3 mm of the centre's: a neighbour sharing the pixel).
std::vector<int> VisibleFaces(const geometry::TriMesh& organ, const Eigen::Isometry3d& T, const geometry::PinholeCamera& cam,
                              const geometry::RenderBuffers& b, std::vector<Eigen::Vector3d>* centres_camera) {
  std::vector<int> out;
  for (Eigen::Index f = 0; f < organ.F.rows(); ++f) {
    const Eigen::Vector3d c =
        T * ((organ.V.row(organ.F(f, 0)) + organ.V.row(organ.F(f, 1)) + organ.V.row(organ.F(f, 2))).transpose() / 3.0);
    if (c.z() <= 1.0) continue;
    const Eigen::Vector2d px = cam.Project(c);
    const int x = static_cast<int>(std::lround(px.x())), y = static_cast<int>(std::lround(px.y()));
    if (x < 0 || y < 0 || x >= b.width || y >= b.height) continue;
    const std::size_t i = b.index(x, y);
    if (b.face[i] != f && !(b.depth[i] > c.z() - 0.3f)) continue;
    out.push_back(static_cast<int>(f));
    if (centres_camera) centres_camera->push_back(c);
  }
  return out;
}

std::vector<cv::Point2f> ProjectRaw(const std::vector<Eigen::Vector3d>& pts, const io::CameraIntrinsics& cam) {
  std::vector<cv::Point3f> p3;
  for (const auto& p : pts) p3.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
  std::vector<cv::Point2f> px;
  if (!p3.empty()) cv::projectPoints(p3, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), io::CameraMatrix(cam), io::DistortionRow(cam), px);
  return px;
}

}  // namespace

void SafetyTruth::SetArea(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Isometry3d& T) {
  geometry::Rasterize(organ_, T, pinhole_, &buffers_);
  std::vector<Eigen::Vector3d> centres;
  const std::vector<int> faces = VisibleFaces(organ_, T, pinhole_, buffers_, &centres);
  const std::vector<cv::Point2f> px = ProjectRaw(centres, calibration_.left);
  std::vector<cv::Point2f> poly;
  for (const auto& p : polygon) poly.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  faces_.clear();
  for (std::size_t i = 0; i < faces.size(); ++i)
    if (cv::pointPolygonTest(poly, px[i], false) >= 0) faces_.insert(faces[i]);
}

geometry::TriMesh SafetyTruth::Patch() const {
  geometry::TriMesh m;
  m.V = organ_.V;
  m.F.resize(static_cast<Eigen::Index>(faces_.size()), 3);
  Eigen::Index k = 0;
  for (int f : faces_) m.F.row(k++) = organ_.F.row(f);
  return m;
}

cv::Mat SafetyTruth::Mask(const Eigen::Isometry3d& T) {
  geometry::Rasterize(organ_, T, pinhole_, &buffers_);
  cv::Mat pin = cv::Mat::zeros(buffers_.height, buffers_.width, CV_8UC3);
  for (int y = 0; y < buffers_.height; ++y)
    for (int x = 0; x < buffers_.width; ++x) {
      const int f = buffers_.face[buffers_.index(x, y)];
      if (f >= 0 && faces_.count(f)) pin.at<cv::Vec3b>(y, x) = cv::Vec3b(255, 255, 255);
    }
  cv::Mat raw = lens_->Apply(pin), grey;
  cv::cvtColor(raw, grey, cv::COLOR_BGR2GRAY);
  cv::threshold(grey, grey, 127, 255, cv::THRESH_BINARY);
  return grey;
}

std::vector<Eigen::Vector2d> SafetyTruth::SimulateArea(const Eigen::Isometry3d& T, double radius_mm) {
  geometry::Rasterize(organ_, T, pinhole_, &buffers_);
  const Eigen::MatrixX3d n = geometry::VertexNormals(organ_);
  // The centre: the covered pixel nearest the principal point whose surface faces the camera.
  double best = std::numeric_limits<double>::infinity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (int y = 0; y < buffers_.height; y += 2)
    for (int x = 0; x < buffers_.width; x += 2) {
      const int f = buffers_.face[buffers_.index(x, y)];
      if (f < 0) continue;
      const double d = std::hypot(x - pinhole_.cx, y - pinhole_.cy);
      if (d >= best) continue;
      const Eigen::Vector3d p = geometry::SurfacePoint(organ_, buffers_, x, y);
      const Eigen::Vector3d normal = T.linear() * (n.row(organ_.F(f, 0)) + n.row(organ_.F(f, 1)) + n.row(organ_.F(f, 2))).transpose().normalized();
      const Eigen::Vector3d view = -(T * p).normalized();
      if (normal.dot(view) < 0.6) continue;
      best = d;
      centre = p;
    }
  if (!std::isfinite(best)) return {};
  std::vector<Eigen::Vector3d> centres;
  const std::vector<int> faces = VisibleFaces(organ_, T, pinhole_, buffers_, &centres);
  std::vector<Eigen::Vector3d> inside;
  const Eigen::Vector3d c_cam = T * centre;
  for (std::size_t i = 0; i < faces.size(); ++i)
    if ((centres[i] - c_cam).norm() <= radius_mm) inside.push_back(centres[i]);
  const std::vector<cv::Point2f> px = ProjectRaw(inside, calibration_.left);
  if (px.size() < 3) return {};
  std::vector<cv::Point2f> hull, simple;
  cv::convexHull(px, hull);
  cv::approxPolyDP(hull, simple, 1.5, true);
  std::vector<Eigen::Vector2d> out;
  for (const auto& p : simple) out.emplace_back(p.x, p.y);
  return out;
}

}  // namespace resectar::eval
