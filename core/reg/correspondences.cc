#include "core/reg/correspondences.h"

#include <cmath>
#include <limits>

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
