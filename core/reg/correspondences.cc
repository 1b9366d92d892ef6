#include "core/reg/correspondences.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

namespace resectar::reg {

std::vector<ContourMatch> MatchContours(const geometry::TriMesh& mesh, const Eigen::Isometry3d& camera_from_mesh,
                                        const geometry::PinholeCamera& camera,
                                        const std::vector<io::Polyline2d>& fragments, double max_distance_px) {
  geometry::RenderBuffers b;
  geometry::RasterOptions ro;
  ro.cull_back_faces = true;
  geometry::Rasterize(mesh, camera_from_mesh, camera, &b, ro);
  // Boundary pixels on the image border are where the image cuts the surface off, not its
  // silhouette: they do not take part.
  std::vector<Eigen::Vector2i> boundary;
  for (const Eigen::Vector2i& p : geometry::SilhouetteBoundary(b)) {
    if (p.x() > 0 && p.y() > 0 && p.x() < camera.width - 1 && p.y() < camera.height - 1) boundary.push_back(p);
  }
  std::vector<ContourMatch> out;
  if (boundary.empty()) return out;
  // Nearest boundary pixel for every pixel at once: a distance transform whose labels name the
  // zero (boundary) pixels.
  cv::Mat src(camera.height, camera.width, CV_8U, cv::Scalar(255));
  for (const auto& p : boundary) src.at<unsigned char>(p.y(), p.x()) = 0;
  cv::Mat dist, labels;
  cv::distanceTransform(src, dist, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
  std::vector<Eigen::Vector2i> of_label(boundary.size() + 1, Eigen::Vector2i(-1, -1));
  for (const auto& p : boundary) of_label[labels.at<int>(p.y(), p.x())] = p;
  for (const auto& fragment : fragments) {
    for (const Eigen::Vector2d& c : fragment) {
      const int x = static_cast<int>(std::lround(c.x())), y = static_cast<int>(std::lround(c.y()));
      if (x < 0 || y < 0 || x >= camera.width || y >= camera.height) continue;
      const int label = labels.at<int>(y, x);
      if (label <= 0 || label >= static_cast<int>(of_label.size())) continue;
      const Eigen::Vector2i s = of_label[label];
      if (s.x() < 0) continue;
      const double d = (Eigen::Vector2d(s.x(), s.y()) - c).norm();
      if (d > max_distance_px) continue;
      ContourMatch m;
      m.contour = c;
      m.silhouette = s;
      const std::size_t k = b.index(s.x(), s.y());
      m.face = b.face[k];
      const double w1 = b.bary[2 * k], w2 = b.bary[2 * k + 1];
      m.bary = Eigen::Vector3d(1.0 - w1 - w2, w1, w2);
      m.distance_px = d;
      out.push_back(m);
    }
  }
  return out;
}

}  // namespace resectar::reg
