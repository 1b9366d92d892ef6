#include "core/reg/correspondences.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace resectar::reg {

namespace {

struct Crop {
  int x = 0, y = 0, width = 0, height = 0;
};

// The pixels the mesh can cover: its vertices' projected bounding box grown by 2 px and cut to
// the image (empty when it misses the image); the whole image when a vertex is behind the
// near plane.
Crop ProjectedCrop(const geometry::TriMesh& mesh, const Eigen::Isometry3d& camera_from_mesh,
                   const geometry::PinholeCamera& camera, double near_mm) {
  double x0 = std::numeric_limits<double>::infinity(), y0 = x0, x1 = -x0, y1 = -x0;
  for (Eigen::Index i = 0; i < mesh.V.rows(); ++i) {
    const Eigen::Vector3d p = camera_from_mesh * Eigen::Vector3d(mesh.V.row(i).transpose());
    if (!(p.z() >= near_mm)) return {0, 0, camera.width, camera.height};
    const Eigen::Vector2d u = camera.Project(p);
    x0 = std::min(x0, u.x());
    y0 = std::min(y0, u.y());
    x1 = std::max(x1, u.x());
    y1 = std::max(y1, u.y());
  }
  if (mesh.V.rows() == 0) return {};
  Crop c;
  c.x = static_cast<int>(std::max(0.0, std::floor(x0) - 2));
  c.y = static_cast<int>(std::max(0.0, std::floor(y0) - 2));
  const int xe = static_cast<int>(std::min<double>(camera.width - 1, std::ceil(x1) + 2));
  const int ye = static_cast<int>(std::min<double>(camera.height - 1, std::ceil(y1) + 2));
  c.width = xe - c.x + 1;
  c.height = ye - c.y + 1;
  if (c.width <= 0 || c.height <= 0 || c.x >= camera.width || c.y >= camera.height) return {};
  return c;
}

}  // namespace

std::vector<ContourMatch> MatchContours(const geometry::TriMesh& mesh, const Eigen::Isometry3d& camera_from_mesh,
                                        const geometry::PinholeCamera& camera,
                                        const std::vector<io::Polyline2d>& fragments, double max_distance_px) {
  // The render covers only the mesh's projected bounding box (2 px wider, within the image),
  // so the buffers cleared and scanned for the boundary are the organ's, not the keyframe's.
  // (On the default phantom the organ fills most of its box and drawing dominates: no
  // measurable gain there, issue 17's note.) The crop shifts the principal point by whole
  // pixels, so pixel centres are the image's. A vertex behind the near plane leaves the
  // bounding box unknown: the whole image is drawn.
  geometry::RasterOptions ro;
  ro.cull_back_faces = true;
  const Crop crop = ProjectedCrop(mesh, camera_from_mesh, camera, ro.near_mm);
  std::vector<ContourMatch> out;
  if (crop.width <= 0 || crop.height <= 0) return out;
  geometry::PinholeCamera cropped = camera;
  cropped.width = crop.width;
  cropped.height = crop.height;
  cropped.cx -= crop.x;
  cropped.cy -= crop.y;
  thread_local geometry::RenderBuffers b;  // reused: the registration renders every iteration
  geometry::Rasterize(mesh, camera_from_mesh, cropped, &b, ro);
  // Boundary pixels on the image border are where the image cuts the surface off, not its
  // silhouette: they do not take part. (The crop's own border is never covered unless it is
  // the image's.)
  std::vector<Eigen::Vector2i> boundary, boundary_in_crop;
  for (const Eigen::Vector2i& q : geometry::SilhouetteBoundary(b)) {
    const Eigen::Vector2i p(q.x() + crop.x, q.y() + crop.y);
    if (p.x() > 0 && p.y() > 0 && p.x() < camera.width - 1 && p.y() < camera.height - 1) {
      boundary.push_back(p);
      boundary_in_crop.push_back(q);
    }
  }
  if (boundary.empty()) return out;
  // The nearest boundary pixel of each contour pixel, exactly, through a grid of buckets of
  // boundary pixels searched in rings out to max_distance_px. (A distance transform of the
  // whole image, OpenCV's labelled one, did the same for every pixel and cost 8 % of the
  // registration; a contour keyframe has only about a thousand contour pixels.)
  constexpr int kCell = 16;
  const int gw = (camera.width + kCell - 1) / kCell, gh = (camera.height + kCell - 1) / kCell;
  std::vector<int> start(static_cast<std::size_t>(gw) * gh + 1, 0), order(boundary.size());
  for (const auto& p : boundary) ++start[static_cast<std::size_t>(p.y() / kCell) * gw + p.x() / kCell + 1];
  for (std::size_t k = 1; k < start.size(); ++k) start[k] += start[k - 1];
  {
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < boundary.size(); ++i) {
      order[fill[static_cast<std::size_t>(boundary[i].y() / kCell) * gw + boundary[i].x() / kCell]++] = static_cast<int>(i);
    }
  }
  const int max_ring = static_cast<int>(std::ceil(max_distance_px / kCell)) + 1;
  auto nearest = [&](const Eigen::Vector2d& c) {
    const int cx = static_cast<int>(c.x()) / kCell, cy = static_cast<int>(c.y()) / kCell;
    int best = -1;
    double best_d2 = std::numeric_limits<double>::infinity();
    for (int ring = 0; ring <= max_ring; ++ring) {
      // Every cell at Chebyshev distance `ring`; once a hit is nearer than the ring's inner
      // edge, no farther ring can hold a nearer one.
      if (best >= 0 && std::sqrt(best_d2) <= (ring - 1) * kCell) break;
      for (int gy = cy - ring; gy <= cy + ring; ++gy) {
        if (gy < 0 || gy >= gh) continue;
        const bool edge_row = gy == cy - ring || gy == cy + ring;
        for (int gx = cx - ring; gx <= cx + ring; gx += edge_row ? 1 : 2 * ring) {
          if (gx >= 0 && gx < gw) {
            const std::size_t cell = static_cast<std::size_t>(gy) * gw + gx;
            for (int k = start[cell]; k < start[cell + 1]; ++k) {
              const Eigen::Vector2i& p = boundary[order[k]];
              const double d2 = (Eigen::Vector2d(p.x(), p.y()) - c).squaredNorm();
              if (d2 < best_d2) {
                best_d2 = d2;
                best = order[k];
              }
            }
          }
          if (ring == 0) break;
        }
      }
    }
    return best;
  };
  for (const auto& fragment : fragments) {
    for (const Eigen::Vector2d& c : fragment) {
      const int x = static_cast<int>(std::lround(c.x())), y = static_cast<int>(std::lround(c.y()));
      if (x < 0 || y < 0 || x >= camera.width || y >= camera.height) continue;
      const int nb = nearest(c);
      if (nb < 0) continue;
      const Eigen::Vector2i s = boundary[nb];
      const double d = (Eigen::Vector2d(s.x(), s.y()) - c).norm();
      if (d > max_distance_px) continue;
      ContourMatch m;
      m.contour = c;
      m.silhouette = s;
      const Eigen::Vector2i& sc = boundary_in_crop[nb];
      const std::size_t k = b.index(sc.x(), sc.y());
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
