#include "core/geometry/rasterizer.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace resectar::geometry {

namespace {

// Edge function of the directed edge a→b at p (twice the signed area of a, b, p).
inline double Edge(const Eigen::Vector2d& a, const Eigen::Vector2d& b, double px, double py) {
  return (b.x() - a.x()) * (py - a.y()) - (b.y() - a.y()) * (px - a.x());
}

// Top-left rule for a triangle whose edge functions are positive inside (after orientation
// normalisation): with y down, a "top" edge is horizontal with the inside below it, a "left"
// edge goes upwards.
inline bool TopLeft(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const double dx = b.x() - a.x(), dy = b.y() - a.y();
  return (dy == 0.0 && dx > 0.0) || dy < 0.0;
}

}  // namespace

void Rasterize(const TriMesh& mesh, const Eigen::Isometry3d& camera_from_model,
               const PinholeCamera& cam, RenderBuffers* out, const RasterOptions& options) {
  out->width = cam.width;
  out->height = cam.height;
  const std::size_t n = static_cast<std::size_t>(cam.width) * cam.height;
  out->depth.assign(n, std::numeric_limits<float>::infinity());
  out->face.assign(n, -1);
  out->bary.resize(2 * n);  // meaningful only where face >= 0: not cleared
  out->skipped_near = 0;
  // Raw pointers: stores through the vectors' elements could otherwise alias their own data
  // pointers, and the compiler would reload them for every pixel.
  float* const depth_buf = out->depth.data();
  std::int32_t* const face_buf = out->face.data();
  float* const bary_buf = out->bary.data();
  const int width = cam.width;
  // Vertices in camera coordinates and pixels, once.
  const Eigen::Index nv = mesh.V.rows();
  std::vector<Eigen::Vector3d> pc(static_cast<std::size_t>(nv));
  std::vector<Eigen::Vector2d> px(static_cast<std::size_t>(nv));
  for (Eigen::Index i = 0; i < nv; ++i) {
    pc[i] = camera_from_model * Eigen::Vector3d(mesh.V.row(i).transpose());
    px[i] = pc[i].z() > 0 ? cam.Project(pc[i]) : Eigen::Vector2d::Zero();
  }
  for (Eigen::Index f = 0; f < mesh.F.rows(); ++f) {
    int i0 = mesh.F(f, 0), i1 = mesh.F(f, 1), i2 = mesh.F(f, 2);
    const double z0 = pc[i0].z(), z1 = pc[i1].z(), z2 = pc[i2].z();
    if (z0 < options.near_mm || z1 < options.near_mm || z2 < options.near_mm) {
      if (z0 > 0 || z1 > 0 || z2 > 0) ++out->skipped_near;
      continue;
    }
    Eigen::Vector2d a = px[i0], b = px[i1], c = px[i2];
    double area = Edge(a, b, c.x(), c.y());
    if (area == 0.0) continue;
    // Seen from the camera, an outward face of a closed surface runs clockwise in the image
    // (y down) when it faces away: positive area here.
    if (options.cull_back_faces && area > 0) continue;
    // Normalise to positive area; remember the swap so barycentrics refer to the face's order.
    bool swapped = false;
    if (area < 0) {
      std::swap(b, c);
      area = -area;
      swapped = true;
    }
    const double za = z0, zb = swapped ? z2 : z1, zc = swapped ? z1 : z2;
    const int x_lo = std::max(0, static_cast<int>(std::ceil(std::min({a.x(), b.x(), c.x()}))));
    const int x_hi = std::min(cam.width - 1, static_cast<int>(std::floor(std::max({a.x(), b.x(), c.x()}))));
    const int y_lo = std::max(0, static_cast<int>(std::ceil(std::min({a.y(), b.y(), c.y()}))));
    const int y_hi = std::min(cam.height - 1, static_cast<int>(std::floor(std::max({a.y(), b.y(), c.y()}))));
    if (x_lo > x_hi || y_lo > y_hi) continue;
    const bool tl_bc = TopLeft(b, c), tl_ca = TopLeft(c, a), tl_ab = TopLeft(a, b);
    const double inv_area = 1.0 / area;
    // Edge functions are affine in (x, y): evaluate at each row start, then step along x.
    const double da = -(c.y() - b.y()), db = -(a.y() - c.y()), dc = -(b.y() - a.y());
    const double ka = inv_area / za, kb = inv_area / zb, kc = inv_area / zc;
    const float fka = static_cast<float>(ka), fkb = static_cast<float>(kb), fkc = static_cast<float>(kc);
    // The fill rule as thresholds: a pixel is inside an edge when w > 0, or w == 0 on a top or
    // left edge; w > 0 is w >= the smallest positive double, so one comparison per edge.
    constexpr double kTiny = std::numeric_limits<double>::denorm_min();
    const double ta = tl_bc ? 0.0 : kTiny, tb = tl_ca ? 0.0 : kTiny, tc = tl_ab ? 0.0 : kTiny;
    const double d[3] = {da, db, dc};
    const double inv_d[3] = {da != 0 ? 1.0 / da : 0.0, db != 0 ? 1.0 / db : 0.0, dc != 0 ? 1.0 / dc : 0.0};
    // Row steps of the edge functions (they are affine in y too).
    const double ey[3] = {c.x() - b.x(), a.x() - c.x(), b.x() - a.x()};
    double r0[3] = {Edge(b, c, x_lo, y_lo), Edge(c, a, x_lo, y_lo), Edge(a, b, x_lo, y_lo)};
    for (int y = y_lo; y <= y_hi; ++y, r0[0] += ey[0], r0[1] += ey[1], r0[2] += ey[2]) {
      const double* w0 = r0;
      // The row's span inside all three edges, from the edge functions' zero crossings, widened
      // by a pixel on each side: the exact per-pixel test below (with the fill rule) decides, so
      // the result is the same as testing the whole bounding box, without visiting its empty
      // half.
      double lo = 0.0, hi = x_hi - x_lo;
      bool empty = false;
      for (int e = 0; e < 3; ++e) {
        if (d[e] > 0) {
          lo = std::max(lo, -w0[e] * inv_d[e]);
        } else if (d[e] < 0) {
          hi = std::min(hi, -w0[e] * inv_d[e]);
        } else if (w0[e] < 0) {
          empty = true;
        }
      }
      if (empty || lo > hi + 2.0) continue;
      const int s0 = x_lo + std::max(0, static_cast<int>(std::floor(lo)) - 1);
      const int s1 = x_lo + std::min(x_hi - x_lo, static_cast<int>(std::ceil(hi)) + 1);
      // Evaluated directly at the span start (not stepped) so rounding matches a fresh Edge().
      double wa = Edge(b, c, s0, y), wb = Edge(c, a, s0, y), wc = Edge(a, b, s0, y);
      std::size_t k = static_cast<std::size_t>(y) * width + s0;
      for (int x = s0; x <= s1; ++x, ++k, wa += da, wb += db, wc += dc) {
        if (!((wa >= ta) & (wb >= tb) & (wc >= tc))) continue;
        // Perspective-correct interpolation: screen weights / depth, renormalised. In float:
        // the outputs are floats, and float division is about twice as fast (the inside test
        // above stays in double, so coverage is exact).
        const float la = static_cast<float>(wa) * fka, lb = static_cast<float>(wb) * fkb, lc = static_cast<float>(wc) * fkc;
        const float z = 1.0f / (la + lb + lc);
        if (z >= depth_buf[k]) continue;
        depth_buf[k] = z;
        face_buf[k] = static_cast<std::int32_t>(f);
        // Weights of the face's vertices 1 and 2.
        bary_buf[2 * k] = (swapped ? lc : lb) * z;
        bary_buf[2 * k + 1] = (swapped ? lb : lc) * z;
      }
    }
  }
}

std::vector<Eigen::Vector2i> SilhouetteBoundary(const RenderBuffers& b) {
  std::vector<Eigen::Vector2i> out;
  for (int y = 0; y < b.height; ++y) {
    for (int x = 0; x < b.width; ++x) {
      if (!b.covered(x, y)) continue;
      const bool edge = x == 0 || y == 0 || x == b.width - 1 || y == b.height - 1 ||
                        !b.covered(x - 1, y) || !b.covered(x + 1, y) || !b.covered(x, y - 1) ||
                        !b.covered(x, y + 1);
      if (edge) out.emplace_back(x, y);
    }
  }
  return out;
}

Eigen::Vector3d SurfacePoint(const TriMesh& mesh, const RenderBuffers& b, int x, int y) {
  const std::size_t k = b.index(x, y);
  const int f = b.face[k];
  const double w1 = b.bary[2 * k], w2 = b.bary[2 * k + 1];
  return (1.0 - w1 - w2) * mesh.V.row(mesh.F(f, 0)).transpose() + w1 * mesh.V.row(mesh.F(f, 1)).transpose() +
         w2 * mesh.V.row(mesh.F(f, 2)).transpose();
}

Eigen::Isometry3d CameraLookingAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                  double roll, const Eigen::Vector3d& up_hint) {
  const Eigen::Vector3d z = (target - eye).normalized();
  Eigen::Vector3d up = up_hint.normalized();
  if (std::abs(z.dot(up)) > 0.99) up = z.unitOrthogonal();
  Eigen::Vector3d x = z.cross(up).normalized();
  Eigen::Vector3d y = z.cross(x);
  const Eigen::AngleAxisd r(roll, z);
  x = r * x;
  y = r * y;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().row(0) = x.transpose();
  T.linear().row(1) = y.transpose();
  T.linear().row(2) = z.transpose();
  T.translation() = -T.linear() * eye;
  return T;
}

bool FirstHit(const TriMesh& mesh, const Eigen::Vector3d& eye, const Eigen::Vector3d& target, Eigen::Vector3d* hit) {
  PinholeCamera cam;
  cam.width = cam.height = 1;
  cam.fx = cam.fy = 1e4;
  cam.cx = cam.cy = 0;
  const Eigen::Isometry3d camera_from_world = CameraLookingAt(eye, target);
  RenderBuffers b;
  Rasterize(mesh, camera_from_world, cam, &b);
  if (!b.covered(0, 0)) return false;
  const Eigen::Vector3d d = (target - eye).normalized();
  *hit = eye + d * (b.depth[0] / d.dot(camera_from_world.linear().row(2).transpose()));
  return true;
}

}  // namespace resectar::geometry
