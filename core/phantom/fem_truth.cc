#include "core/phantom/fem_truth.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <unordered_map>

#include "core/base/error.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/geometry/surface_ops.h"
#include "core/geometry/surface_repair.h"

namespace resectar::phantom {

namespace fs = std::filesystem;
using geometry::TriMesh;
using nlohmann::json;

bool FemTruthOptions::Check() const {
  RESECTAR_CHECK_OPTION(element_size_mm >= 1.0 && element_size_mm <= 20.0);
  RESECTAR_CHECK_OPTION(young_min_kpa > 0 && young_max_kpa >= young_min_kpa);
  RESECTAR_CHECK_OPTION(poisson_min >= 0 && poisson_max < 0.5 && poisson_max >= poisson_min);
  RESECTAR_CHECK_OPTION(tumour_stiffness_min >= 1 && tumour_stiffness_max >= tumour_stiffness_min);
  RESECTAR_CHECK_OPTION(tools >= 0 && tools <= 2);
  RESECTAR_CHECK_OPTION(push_min_mm >= 0 && push_max_mm >= push_min_mm);
  RESECTAR_CHECK_OPTION(patch_min_mm > 0 && patch_max_mm >= patch_min_mm);
  RESECTAR_CHECK_OPTION(base_clamp_mm > 0);
  return solver.Check();
}

Eigen::Matrix<double, 10, 1> QuadraticTetShape(const Eigen::Vector4d& L) {
  Eigen::Matrix<double, 10, 1> N;
  for (int i = 0; i < 4; ++i) N[i] = L[i] * (2.0 * L[i] - 1.0);
  for (int e = 0; e < 6; ++e) N[4 + e] = 4.0 * L[prep::kC3D10Edges[e][0]] * L[prep::kC3D10Edges[e][1]];
  return N;
}

namespace {

// Point location in a tet mesh: a uniform grid of element bounding boxes (written here: the
// queries are a few thousand points once per phantom, and CGAL's AABB tree is kept to
// core/geometry's one translation unit).
class TetLocator {
 public:
  explicit TetLocator(const prep::QuadraticTetMesh& m) : m_(m) {
    lo_ = m.V.colwise().minCoeff().transpose();
    const Eigen::Vector3d hi = m.V.colwise().maxCoeff().transpose();
    double mean_edge = 0.0;
    inv_.resize(m.T.rows());
    for (Eigen::Index t = 0; t < m.T.rows(); ++t) {
      Eigen::Matrix3d D;
      for (int k = 0; k < 3; ++k) D.col(k) = (m.V.row(m.T(t, k + 1)) - m.V.row(m.T(t, 0))).transpose();
      inv_[t] = D.inverse();
      mean_edge += D.col(0).norm() / m.T.rows();
    }
    cell_ = std::max(1e-3, 2.0 * mean_edge);
    dims_ = ((hi - lo_) / cell_).array().floor().cast<int>() + 1;
    for (Eigen::Index t = 0; t < m.T.rows(); ++t) {
      Eigen::Vector3d a = m.V.row(m.T(t, 0)).transpose(), b = a;
      for (int k = 1; k < 4; ++k) {
        a = a.cwiseMin(m.V.row(m.T(t, k)).transpose());
        b = b.cwiseMax(m.V.row(m.T(t, k)).transpose());
      }
      const Eigen::Vector3i c0 = Cell(a), c1 = Cell(b);
      for (int z = c0.z(); z <= c1.z(); ++z)
        for (int y = c0.y(); y <= c1.y(); ++y)
          for (int x = c0.x(); x <= c1.x(); ++x) grid_[Key(x, y, z)].push_back(static_cast<int>(t));
    }
  }
  // The element containing p, or the one p is least outside of (its barycentric coordinates).
  int Locate(const Eigen::Vector3d& p, Eigen::Vector4d* L) const {
    int best = -1;
    double best_min = -1e300;
    auto consider = [&](int x, int y, int z) {
      const auto it = grid_.find(Key(x, y, z));
      if (it == grid_.end()) return;
      for (int t : it->second) {
        const Eigen::Vector3d l = inv_[t] * (p - m_.V.row(m_.T(t, 0)).transpose());
        const Eigen::Vector4d b(1.0 - l.sum(), l.x(), l.y(), l.z());
        if (b.minCoeff() > best_min) {
          best_min = b.minCoeff();
          best = t;
          *L = b;
        }
      }
    };
    const Eigen::Vector3i c = Cell(p);
    consider(c.x(), c.y(), c.z());
    for (int r = 1; best_min < -1e-9 && r <= 2; ++r)  // not inside one: widen the search
      for (int z = c.z() - r; z <= c.z() + r; ++z)
        for (int y = c.y() - r; y <= c.y() + r; ++y)
          for (int x = c.x() - r; x <= c.x() + r; ++x) consider(x, y, z);
    return best;
  }

 private:
  Eigen::Vector3i Cell(const Eigen::Vector3d& p) const {
    return ((p - lo_) / cell_).array().floor().cast<int>().cwiseMax(0).cwiseMin(dims_.array() - 1);
  }
  long long Key(int x, int y, int z) const {
    if (x < 0 || y < 0 || z < 0 || x >= dims_.x() || y >= dims_.y() || z >= dims_.z()) return -1;
    return (static_cast<long long>(z) * dims_.y() + y) * dims_.x() + x;
  }
  const prep::QuadraticTetMesh& m_;
  std::vector<Eigen::Matrix3d> inv_;
  Eigen::Vector3d lo_;
  Eigen::Vector3i dims_;
  double cell_ = 1.0;
  std::unordered_map<long long, std::vector<int>> grid_;
};

// Nodes on the mesh's boundary (corners and midside nodes of faces used by one element only).
std::vector<bool> BoundaryNodes(const prep::QuadraticTetMesh& m) {
  static const int faces[4][3] = {{0, 1, 2}, {0, 1, 3}, {1, 2, 3}, {0, 2, 3}};
  std::map<std::array<int, 3>, std::pair<int, int>> count;  // sorted corners → (uses, element·4 + face)
  for (Eigen::Index t = 0; t < m.T.rows(); ++t)
    for (int f = 0; f < 4; ++f) {
      std::array<int, 3> k = {m.T(t, faces[f][0]), m.T(t, faces[f][1]), m.T(t, faces[f][2])};
      std::sort(k.begin(), k.end());
      auto& c = count[k];
      ++c.first;
      c.second = static_cast<int>(t) * 4 + f;
    }
  std::vector<bool> on(m.V.rows(), false);
  for (const auto& [k, c] : count) {
    if (c.first != 1) continue;
    const int t = c.second / 4, f = c.second % 4;
    std::set<int> corners = {faces[f][0], faces[f][1], faces[f][2]};
    for (int i : corners) on[m.T(t, i)] = true;
    for (int e = 0; e < 6; ++e)
      if (corners.count(prep::kC3D10Edges[e][0]) && corners.count(prep::kC3D10Edges[e][1])) on[m.T(t, 4 + e)] = true;
  }
  return on;
}

double Uniform(std::mt19937& rng, double lo, double hi) {
  return lo == hi ? lo : std::uniform_real_distribution<double>(lo, hi)(rng);
}

double SurfaceArea(const TriMesh& m) {
  double a = 0.0;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    a += 0.5 * (m.V.row(m.F(f, 1)) - m.V.row(m.F(f, 0))).cross(m.V.row(m.F(f, 2)) - m.V.row(m.F(f, 0))).norm();
  return a;
}

// A surface remeshed for elements of about h: quadric decimation to the triangle count of
// equilateral triangles of edge h (the input when already coarser).
TriMesh Coarsen(const TriMesh& m, double h, const std::string& name) {
  const int target = std::max(60, static_cast<int>(SurfaceArea(m) / (0.433 * h * h)));
  geometry::RepairReport report;
  return geometry::RepairSurface(geometry::DecimateSurface(m, target), name, geometry::RepairOptions(), &report);
}

}  // namespace

Eigen::MatrixX3d RoundDisplacement(Eigen::MatrixX3d u) {
  for (Eigen::Index i = 0; i < u.size(); ++i) u.data()[i] = std::round(u.data()[i] * 1e4) / 1e4;
  return u;
}

Eigen::MatrixX3d InterpolateDisplacement(const prep::QuadraticTetMesh& mesh, const Eigen::MatrixX3d& nodal,
                                         const Eigen::MatrixX3d& points) {
  const TetLocator locator(mesh);
  Eigen::MatrixX3d out(points.rows(), 3);
  for (Eigen::Index i = 0; i < points.rows(); ++i) {
    Eigen::Vector4d L;
    const int t = locator.Locate(points.row(i).transpose(), &L);
    if (t < 0) throw base::InputError("a surface point lies outside the simulated mesh: " + std::to_string(i));
    const Eigen::Matrix<double, 10, 1> N = QuadraticTetShape(L);
    Eigen::RowVector3d u = Eigen::RowVector3d::Zero();
    for (int k = 0; k < 10; ++k) u += N[k] * nodal.row(mesh.T(t, k));
    out.row(i) = u;
  }
  return out;
}

FemTruth SimulateFemTruth(const TriMesh& organ, const Eigen::MatrixX3d& organ_normals, const std::vector<TriMesh>& tumours,
                          const FemTruthOptions& o, std::mt19937& rng, const fs::path& work_dir,
                          const base::Progress& progress) {
  base::CheckOptions(o, "fem truth");
  FemTruth truth;
  const auto t0 = std::chrono::steady_clock::now();
  // The mesh: ~h elements; tumours get at least a few elements across (h/2 for small ones).
  const double h = o.element_size_mm;
  std::vector<TriMesh> inner;
  for (const auto& t : tumours) {
    const Eigen::Vector3d size = t.V.colwise().maxCoeff() - t.V.colwise().minCoeff();
    inner.push_back(Coarsen(t, std::min(h, size.minCoeff() / 3.0), "tumour " + std::to_string(inner.size() + 1)));
  }
  prep::TetgenOptions tg;
  tg.radius_edge_ratio = 1.6;
  tg.max_volume_mm3 = h * h * h / (6.0 * std::sqrt(2.0));  // a regular tet of edge h
  truth.mesh = prep::RunTetgenQuadratic(Coarsen(organ, h, "the organ"), inner, "the phantom organ", tg, /*keep_boundary=*/true,
                                        work_dir / "mesh", progress.Sub(0.0, 0.1));
  const prep::QuadraticTetMesh& mesh = truth.mesh;
  truth.seconds_mesh = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  // Materials, drawn per seed.
  CcxLoadCase load;
  const double E = Uniform(rng, o.young_min_kpa, o.young_max_kpa), nu = Uniform(rng, o.poisson_min, o.poisson_max);
  load.materials.push_back({"ORGAN", E, nu, o.density_kg_m3});
  json drawn = {{"organ", {{"young_kpa", E}, {"poisson", nu}, {"law", "neo-Hookean"}}}};
  json tumour_materials = json::array();
  for (std::size_t i = 0; i < tumours.size(); ++i) {
    const double k = Uniform(rng, o.tumour_stiffness_min, o.tumour_stiffness_max);
    load.materials.push_back({"T" + std::to_string(i + 1), E * k, nu, o.density_kg_m3});
    tumour_materials.push_back({{"young_kpa", E * k}, {"stiffness_ratio", k}, {"poisson", nu}});
  }
  drawn["tumours"] = tumour_materials;
  // Support: every node within base_clamp_mm of the lowest point (the tray's contact, clamped).
  const double zmin = mesh.V.col(2).minCoeff();
  for (Eigen::Index i = 0; i < mesh.V.rows(); ++i)
    if (mesh.V(i, 2) < zmin + o.base_clamp_mm) load.fixed_nodes.push_back(static_cast<int>(i));
  if (o.gravity) load.gravity_mm_s2 = {0.0, 0.0, -9810.0};
  // Tools: a rounded instrument tip (a hemisphere of the patch's radius) pressed along the
  // inward normal at a random upper-surface point; the tissue it touches sticks to it. A node at
  // distance ρ from the tool's axis moves with the tip's surface, d − (a − √(a² − ρ²)), so the
  // push fades to nothing at the contact's edge (ρ = √(2ad − d²)) when d < a, and leaves the
  // rim at the shaft's wall when the tool goes deeper than its radius. A flat patch moved as a
  // rigid disc gave a sharp-rimmed pit instead (issue 11's "must look like a tissue push").
  const std::vector<bool> boundary = BoundaryNodes(mesh);
  std::vector<int> upper;
  for (Eigen::Index v = 0; v < organ.V.rows(); ++v)
    if (organ_normals(v, 2) > 0.5) upper.push_back(static_cast<int>(v));
  json tools = json::array();
  std::set<int> pushed;
  for (int k = 0; k < o.tools && !upper.empty(); ++k) {
    const int v = upper[std::uniform_int_distribution<std::size_t>(0, upper.size() - 1)(rng)];
    const Eigen::Vector3d c = organ.V.row(v).transpose(), n = organ_normals.row(v).transpose().normalized();
    const double depth = Uniform(rng, o.push_min_mm, o.push_max_mm), diameter = Uniform(rng, o.patch_min_mm, o.patch_max_mm);
    const double a = 0.5 * diameter;
    int nodes = 0;
    auto push = [&](int i, double u) {
      pushed.insert(i);
      for (int d = 0; d < 3; ++d) load.prescribed.push_back({i, d, -u * n[d]});
      ++nodes;
    };
    for (Eigen::Index i = 0; i < mesh.V.rows(); ++i) {
      if (!boundary[i] || pushed.count(static_cast<int>(i))) continue;
      const Eigen::Vector3d r = mesh.V.row(i).transpose() - c;
      if (r.norm() > a) continue;
      const double rho = (r - r.dot(n) * n).norm();
      const double u = depth - (a - std::sqrt(std::max(0.0, a * a - rho * rho)));
      if (u > 0) push(static_cast<int>(i), u);
    }
    if (nodes == 0) {  // a tip smaller than the elements: the nearest boundary node
      int best = -1;
      double bd = 1e300;
      for (Eigen::Index i = 0; i < mesh.V.rows(); ++i)
        if (boundary[i] && !pushed.count(static_cast<int>(i)) && (mesh.V.row(i).transpose() - c).norm() < bd)
          bd = (mesh.V.row(i).transpose() - c).norm(), best = static_cast<int>(i);
      if (best >= 0) push(best, depth);
    }
    tools.push_back({{"centre_mm", {c.x(), c.y(), c.z()}}, {"direction", {-n.x(), -n.y(), -n.z()}}, {"depth_mm", depth},
                     {"tip", "hemisphere"}, {"tip_diameter_mm", diameter}, {"nodes", nodes}});
  }
  drawn["tools"] = tools;
  // Every supported node reports its reaction: with gravity, their sum must balance the weight.
  load.reaction_nodes = load.fixed_nodes;
  load.reaction_nodes.insert(load.reaction_nodes.end(), pushed.begin(), pushed.end());
  drawn["support"] = {{"model", "clamped base"}, {"clamp_height_mm", o.base_clamp_mm},
                      {"nodes", static_cast<int>(load.fixed_nodes.size())}};
  drawn["gravity_mm_s2"] = o.gravity ? 9810.0 : 0.0;
  drawn["mesh"] = {{"element", "C3D10"}, {"size_mm", h}, {"nodes", static_cast<int>(mesh.V.rows())},
                   {"elements", static_cast<int>(mesh.T.rows())}};
  // The solve: retried with smaller increments when it does not converge.
  const auto t1 = std::chrono::steady_clock::now();
  std::string last_error;
  bool solved = false;
  for (double increment : {0.25, 0.1, 0.04}) {
    load.initial_increment = increment;
    load.max_increments = static_cast<int>(std::ceil(8.0 / increment));
    try {
      truth.solve = RunCalculix(mesh, load, o.solver, work_dir, progress.Sub(0.1, 0.95));
      solved = true;
      break;
    } catch (const base::ExternalProgramError& e) {
      last_error = e.what();
      if (last_error.find("did not converge") == std::string::npos) throw;
      base::LogWarning() << "CalculiX did not converge with increments of " << increment << ": retrying smaller";
    }
  }
  if (!solved) throw base::ExternalProgramError("the phantom's FEM truth did not converge: " + last_error);
  truth.seconds_solve = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  drawn["solver"] = {{"program", "ccx"}, {"version", truth.solve.version}, {"increments", truth.solve.increments},
                     {"iterations", truth.solve.iterations}, {"initial_increment", load.initial_increment}};
  truth.drawn = drawn;

  // The truth surfaces' displacements, at their own vertices.
  // Rounded to 0.1 µm: the phantom's cached solution (phantom_fem.json) holds these numbers
  // exactly, so a case regenerated from it has the bytes of one solved afresh.
  truth.organ_displacement_mm = RoundDisplacement(InterpolateDisplacement(mesh, truth.solve.displacement_mm, organ.V));
  std::vector<double> tumour_moves;
  for (const auto& t : tumours) {
    truth.tumour_displacements_mm.push_back(RoundDisplacement(InterpolateDisplacement(mesh, truth.solve.displacement_mm, t.V)));
    tumour_moves.push_back(truth.tumour_displacements_mm.back().colwise().mean().norm());
  }
  // The equilibrium residual: ccx's own (its largest residual force over the average force at
  // the last iteration; it prints zero once below its tolerance) and, independently, the global
  // balance: the supports' reactions against the weight ρ g V of the meshed volume. ccx's RF is
  // the internal force at the constrained nodes, so the weight those nodes carry directly (the
  // consistent C3D10 load: −V/20 at each corner, V/5 at each midside node) is taken out first.
  double residual = truth.solve.relative_residual;
  if (o.gravity) {
    std::vector<char> constrained(mesh.V.rows(), 0);
    for (int i : load.reaction_nodes) constrained[i] = 1;
    double weight_n = 0.0, on_supports_n = 0.0;
    for (Eigen::Index t = 0; t < mesh.T.rows(); ++t) {
      const Eigen::Vector3d a = mesh.V.row(mesh.T(t, 0)), b = mesh.V.row(mesh.T(t, 1)), c = mesh.V.row(mesh.T(t, 2)),
                            d = mesh.V.row(mesh.T(t, 3));
      const double w = std::abs((b - a).cross(c - a).dot(d - a)) / 6.0 *
                       load.materials[mesh.region[t]].density_kg_m3 * 1e-12 * 9810.0;
      weight_n += w;
      for (int k = 0; k < 10; ++k)
        if (constrained[mesh.T(t, k)]) on_supports_n += w * (k < 4 ? -1.0 / 20.0 : 1.0 / 5.0);
    }
    const double imbalance = (truth.solve.reaction_n - Eigen::Vector3d(0, 0, weight_n - on_supports_n)).norm() / weight_n;
    truth.drawn["weight_n"] = weight_n;
    truth.drawn["reaction_imbalance"] = imbalance;
    residual = std::max(residual, imbalance);
  }
  truth.volume_change = VolumeChange(mesh, truth.solve.displacement_mm);
  std::vector<double> dj(truth.volume_change.data(), truth.volume_change.data() + truth.volume_change.size());
  std::vector<double> moves;
  for (Eigen::Index i = 0; i < truth.organ_displacement_mm.rows(); ++i) moves.push_back(truth.organ_displacement_mm.row(i).norm());
  truth.checks = {{"truth_volume_change", base::Distribution(dj)},
                  {"truth_equilibrium_residual", residual},
                  {"truth_surface_displacement_mm", base::Distribution(moves)},
                  {"truth_tumour_displacement_mm", base::Distribution(tumour_moves)}};
  progress.Report(1.0, "FEM truth: " + std::to_string(mesh.T.rows()) + " C3D10 elements solved");
  return truth;
}

}  // namespace resectar::phantom
