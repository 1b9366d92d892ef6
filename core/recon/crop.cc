#include "core/recon/crop.h"

#include <map>

#include "core/base/error.h"

namespace resectar::recon {

bool InsidePolygon(const io::Polyline2d& poly, const Eigen::Vector2d& p) {
  bool inside = false;
  for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const Eigen::Vector2d& a = poly[i];
    const Eigen::Vector2d& b = poly[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) && p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x()) {
      inside = !inside;
    }
  }
  return inside;
}

io::PointCloud CropCloud(const io::PointCloud& cloud, const io::CropAnnotations& crop, const std::vector<CropView>& views,
                         std::vector<char>* kept) {
  std::map<int, const CropView*> by_frame;
  for (const auto& v : views) by_frame[v.frame] = &v;
  std::vector<std::pair<const CropView*, const io::Polyline2d*>> lassos;
  for (const auto& l : crop.lassos) {
    const auto it = by_frame.find(l.frame);
    if (it == by_frame.end()) {
      throw base::InputError("crop lasso in frame " + std::to_string(l.frame) + ": that keyframe has no pose");
    }
    lassos.emplace_back(it->second, &l.polygon);
  }
  std::vector<Eigen::Index> keep;
  for (Eigen::Index i = 0; i < cloud.points.rows(); ++i) {
    const Eigen::Vector3d p = cloud.points.row(i).transpose();
    bool seen = false, inside_all = true;
    for (const auto& [view, polygon] : lassos) {
      const Eigen::Vector3d q = view->camera_from_world * p;
      if (q.z() <= 0) continue;
      const Eigen::Vector3d h = view->K * q;
      const Eigen::Vector2d px(h.x() / h.z(), h.y() / h.z());
      if (px.x() < -0.5 || px.y() < -0.5 || px.x() > view->width - 0.5 || px.y() > view->height - 0.5) continue;
      seen = true;
      if (!InsidePolygon(*polygon, px)) {
        inside_all = false;
        break;
      }
    }
    if (seen && inside_all) keep.push_back(i);
  }
  if (kept) {
    kept->assign(static_cast<std::size_t>(cloud.points.rows()), 0);
    for (Eigen::Index i : keep) (*kept)[static_cast<std::size_t>(i)] = 1;
  }
  io::PointCloud out;
  const Eigen::Index n = static_cast<Eigen::Index>(keep.size());
  out.points.resize(n, 3);
  if (cloud.has_normals()) out.normals.resize(n, 3);
  if (cloud.has_colors()) out.colors.resize(n, 3);
  for (Eigen::Index k = 0; k < n; ++k) {
    out.points.row(k) = cloud.points.row(keep[k]);
    if (cloud.has_normals()) out.normals.row(k) = cloud.normals.row(keep[k]);
    if (cloud.has_colors()) out.colors.row(k) = cloud.colors.row(keep[k]);
  }
  return out;
}

}  // namespace resectar::recon
