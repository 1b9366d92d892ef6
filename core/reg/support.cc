#include "core/reg/support.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>
#include <vector>

#include <Eigen/Eigenvalues>
#include <nlohmann/json.hpp>

#include "core/geometry/surface_repair.h"

namespace resectar::reg {

nlohmann::json SupportPlane::ToJson() const {
  nlohmann::json j = {{"found", found}, {"message", message}, {"candidates", candidates}};
  if (found) {
    j["normal"] = {normal.x(), normal.y(), normal.z()};
    j["offset_sfm"] = offset;
    j["inliers"] = inliers;
    j["rms_mm"] = rms_mm;
    j["initial_organ_gap_mm"] = organ_gap_mm;
    j["convention"] = "SfM world: n·q = offset_sfm on the plane, the organ on the side n·q > offset_sfm";
  }
  return j;
}

namespace {

// Least-squares plane (centroid, smallest principal axis) of the points [mm].
void FitPlane(const std::vector<Eigen::Vector3d>& p, Eigen::Vector3d* n, double* d) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& x : p) c += x;
  c /= static_cast<double>(p.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const auto& x : p) C += (x - c) * (x - c).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
  *n = es.eigenvectors().col(0).normalized();
  *d = n->dot(c);
}

}  // namespace

SupportPlane FitSupportPlane(const io::PointCloud& dense, const geometry::TriMesh& organ_mm, double s0,
                             const Eigen::Vector3d& camera_sfm, const SupportOptions& o) {
  SupportPlane out;
  if (dense.size() == 0 || organ_mm.V.rows() == 0 || !(s0 > 0)) {
    out.message = "no support: the dense cloud is empty";
    return out;
  }
  // Candidates: an even subsample of the cloud, in mm, away from the posed organ.
  const geometry::SurfaceQuery organ(organ_mm);
  const int n = dense.size();
  const int stride = std::max(1, n / std::max(1, 4 * o.max_candidates));
  std::vector<Eigen::Vector3d> cand;
  for (int k = 0; k < n && static_cast<int>(cand.size()) < o.max_candidates; k += stride) {
    const Eigen::Vector3d q = s0 * dense.points.row(k).transpose();
    if (!q.allFinite()) continue;
    // (Points inside the organ are SfM outliers; RANSAC leaves them out like any other.)
    if (organ.Distance(q) > o.exclusion_mm) cand.push_back(q);
  }
  out.candidates = static_cast<int>(cand.size());
  if (out.candidates < o.min_inliers) {
    out.message = "no support in view: " + std::to_string(out.candidates) + " cloud points off the organ (at least " +
                  std::to_string(o.min_inliers) + " needed)";
    return out;
  }
  // The camera's side of the plane is the organ's; the gap is measured at the initial pose.
  const Eigen::Vector3d camera = s0 * camera_sfm;
  std::mt19937 rng(o.seed);
  std::uniform_int_distribution<int> pick(0, out.candidates - 1);
  int best = 0;
  Eigen::Vector3d best_n = Eigen::Vector3d::UnitZ();
  double best_d = 0.0;
  auto organ_ok = [&](const Eigen::Vector3d& nn, double dd) {
    // Oriented towards the camera, with the organ resting near it.
    const double side = nn.dot(camera) - dd;
    const Eigen::Vector3d sn = side >= 0 ? nn : -nn;
    const double sd = side >= 0 ? dd : -dd;
    const double gap = ((organ_mm.V * sn).array() - sd).minCoeff();
    return std::abs(gap) <= o.max_gap_mm;
  };
  for (int it = 0; it < o.iterations; ++it) {
    const Eigen::Vector3d& a = cand[pick(rng)];
    const Eigen::Vector3d& b = cand[pick(rng)];
    const Eigen::Vector3d& c = cand[pick(rng)];
    Eigen::Vector3d nn = (b - a).cross(c - a);
    if (nn.norm() < 1e-9) continue;
    nn.normalize();
    const double dd = nn.dot(a);
    int count = 0;
    for (const auto& q : cand) count += std::abs(nn.dot(q) - dd) <= o.threshold_mm;
    if (count > best && organ_ok(nn, dd)) {
      best = count;
      best_n = nn;
      best_d = dd;
    }
  }
  if (best < o.min_inliers || best < o.min_inlier_fraction * out.candidates) {
    std::ostringstream m;
    m << "no support in view: the best plane under the organ holds " << best << " of " << out.candidates
      << " off-organ points (needs " << o.min_inliers << " and " << 100 * o.min_inlier_fraction << " %)";
    out.message = m.str();
    return out;
  }
  // Refine: least squares on the inliers, twice.
  std::vector<Eigen::Vector3d> in;
  for (int round = 0; round < 2; ++round) {
    in.clear();
    for (const auto& q : cand)
      if (std::abs(best_n.dot(q) - best_d) <= o.threshold_mm) in.push_back(q);
    if (in.size() < 3) break;
    FitPlane(in, &best_n, &best_d);
  }
  if (best_n.dot(camera) - best_d < 0) {
    best_n = -best_n;
    best_d = -best_d;
  }
  double ss = 0.0;
  for (const auto& q : in) ss += std::pow(best_n.dot(q) - best_d, 2);
  out.found = true;
  out.normal = best_n;
  out.offset = best_d / s0;
  out.inliers = static_cast<int>(in.size());
  out.rms_mm = std::sqrt(ss / std::max<std::size_t>(1, in.size()));
  out.organ_gap_mm = ((organ_mm.V * best_n).array() - best_d).minCoeff();
  if (std::abs(out.organ_gap_mm) > o.max_gap_mm) {
    // The refined plane is not the one the organ rests on (or the initial pose is far off).
    std::ostringstream m;
    m << "no support: the plane fitted to " << out.inliers << " off-organ points has the initially posed organ's lowest point "
      << out.organ_gap_mm << " mm from it (at most " << o.max_gap_mm << " for an organ resting on it)";
    out.message = m.str();
    out.found = false;
    return out;
  }
  std::ostringstream m;
  m << "support plane from " << out.inliers << " of " << out.candidates << " off-organ points (rms " << out.rms_mm
    << " mm); the initial pose's lowest organ point is " << out.organ_gap_mm << " mm above it";
  out.message = m.str();
  return out;
}

}  // namespace resectar::reg
