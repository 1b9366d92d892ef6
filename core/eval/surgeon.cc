#include "core/eval/surgeon.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/eval/metrics.h"
#include "core/geometry/rasterizer.h"
#include "core/recon/crop.h"

namespace resectar::eval {

namespace {

// An orthonormal basis (u, w) of the plane perpendicular to the unit vector a.
void PlaneBasis(const Eigen::Vector3d& a, Eigen::Vector3d* u, Eigen::Vector3d* w) {
  const Eigen::Vector3d helper = std::abs(a.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  *u = a.cross(helper).normalized();
  *w = a.cross(*u);
}

double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d d = b - a;
  const double t = d.squaredNorm() > 0 ? std::clamp((p - a).dot(d) / d.squaredNorm(), 0.0, 1.0) : 0.0;
  return (a + t * d - p).norm();
}

}  // namespace

double CutCone::Clearance(const Eigen::Vector3d& x) const {
  const Eigen::Vector3d v = x - apex;
  const double t = v.dot(axis);
  if (t <= 1e-9) return -v.norm();  // behind the port
  if (loop.empty()) {
    const double r = (v - t * axis).norm();
    return t * std::tan(half_angle) - r;
  }
  // The loop's plane: through the loop's centroid, perpendicular to the axis.
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& p : loop) c += p;
  c /= static_cast<double>(loop.size());
  const double h = (c - apex).dot(axis);
  Eigen::Vector3d u, w;
  PlaneBasis(axis, &u, &w);
  auto in_plane = [&](const Eigen::Vector3d& p) {
    const Eigen::Vector3d q = p - apex;
    const double depth = q.dot(axis);
    const Eigen::Vector3d on = q * (h / std::max(depth, 1e-9));
    return Eigen::Vector2d(on.dot(u), on.dot(w));
  };
  io::Polyline2d polygon;
  for (const auto& p : loop) polygon.push_back(in_plane(p));
  const Eigen::Vector2d px = in_plane(x);
  double d = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < polygon.size(); ++i) d = std::min(d, SegmentDistance(px, polygon[i], polygon[(i + 1) % polygon.size()]));
  const double sign = recon::InsidePolygon(polygon, px) ? 1.0 : -1.0;
  return sign * d * t / h;  // at x's depth
}

CutCone CircularCut(const Eigen::Vector3d& apex, const Eigen::Vector3d& target, double radius_mm) {
  CutCone c;
  c.apex = apex;
  const Eigen::Vector3d v = target - apex;
  c.axis = v.normalized();
  c.half_angle = std::atan2(std::max(0.0, radius_mm), v.norm());
  return c;
}

CutCone LoopCut(const Eigen::Vector3d& apex, std::vector<Eigen::Vector3d> loop) {
  CutCone c;
  c.apex = apex;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& p : loop) centre += p;
  if (!loop.empty()) centre /= static_cast<double>(loop.size());
  c.axis = (centre - apex).normalized();
  c.loop = std::move(loop);
  return c;
}

ResectionOutcome JudgeResection(const CutCone& cut, const geometry::TriMesh& tumour) {
  ResectionOutcome r;
  const Eigen::Index n = tumour.V.rows();
  int inside = 0;
  r.clearance_mm = std::numeric_limits<double>::infinity();
  for (Eigen::Index i = 0; i < n; ++i) {
    const double c = cut.Clearance(tumour.V.row(i).transpose());
    inside += c >= 0;
    r.clearance_mm = std::min(r.clearance_mm, c);
  }
  r.inside_fraction = n > 0 ? static_cast<double>(inside) / n : 0.0;
  r.outcome = n > 0 && inside == n ? Outcome::kNegative : inside > 0 ? Outcome::kContact : Outcome::kMiss;
  const Eigen::Vector3d centroid = n > 0 ? Eigen::Vector3d(tumour.V.colwise().mean().transpose()) : Eigen::Vector3d::Zero();
  r.axis_miss_mm = metrics::DistanceToLine(centroid, cut.apex, cut.apex + cut.axis);
  return r;
}

std::optional<Eigen::Vector3d> FirstSurfaceHit(const geometry::TriMesh& surface, const Eigen::Vector3d& eye,
                                               const Eigen::Vector3d& direction) {
  Eigen::Vector3d hit;
  if (direction.squaredNorm() == 0 || !geometry::FirstHit(surface, eye, eye + direction.normalized() * 100.0, &hit)) return std::nullopt;
  return hit;
}

std::vector<Eigen::Vector3d> EvenlyAlongLoop(const std::vector<Eigen::Vector3d>& loop, int n) {
  std::vector<Eigen::Vector3d> out;
  if (loop.size() < 2 || n <= 0) return loop;
  std::vector<double> s = {0.0};
  for (std::size_t i = 0; i < loop.size(); ++i) s.push_back(s.back() + (loop[(i + 1) % loop.size()] - loop[i]).norm());
  const double total = s.back();
  std::size_t k = 0;
  for (int j = 0; j < n; ++j) {
    const double at = total * j / n;
    while (k + 1 < s.size() && s[k + 1] < at) ++k;
    const double seg = s[k + 1] - s[k];
    const double t = seg > 0 ? (at - s[k]) / seg : 0.0;
    out.push_back(loop[k] + t * (loop[(k + 1) % loop.size()] - loop[k]));
  }
  return out;
}

std::vector<Eigen::Vector3d> MarkDots(const geometry::TriMesh& organ, const Eigen::Isometry3d& scene_from_camera,
                                      const std::vector<Eigen::Vector3d>& directions_camera, double hand_sigma_mm,
                                      std::mt19937& rng) {
  std::normal_distribution<double> jitter(0.0, std::max(0.0, hand_sigma_mm));
  const Eigen::Vector3d eye = scene_from_camera.translation();
  std::vector<Eigen::Vector3d> dots;
  for (const Eigen::Vector3d& d : directions_camera) {
    const Eigen::Vector3d ray = scene_from_camera.linear() * d;
    const auto hit = FirstSurfaceHit(organ, eye, ray);
    if (!hit) continue;
    // The hand's error, perpendicular to the line of sight, then back onto the surface along the
    // line of sight (the marker touches tissue).
    Eigen::Vector3d u, w;
    PlaneBasis(ray.normalized(), &u, &w);
    const Eigen::Vector3d moved = *hit + jitter(rng) * u + jitter(rng) * w;
    const auto on = FirstSurfaceHit(organ, eye, moved - eye);
    dots.push_back(on ? *on : *hit);
  }
  return dots;
}

}  // namespace resectar::eval
