// The phantoms' independent mechanics (issue 11) against closed forms: TetGen's quadratic
// tetrahedra in CalculiX's C3D10 order, the volume-change measure, a neo-Hookean block in
// uniaxial stretch at 20 % (the nominal stress of CalculiX's compressible neo-Hookean law,
// solved for the free lateral stretch) and a column under its own weight (the small-strain
// limit u = ρ g H² / 2E).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "core/base/process.h"
#include "core/geometry/shapes.h"
#include "core/geometry/surface_repair.h"
#include "core/phantom/calculix.h"
#include "core/phantom/fem_truth.h"
#include "core/prep/tetgen.h"

namespace fs = std::filesystem;
using resectar::geometry::TriMesh;
using resectar::phantom::CcxLoadCase;
using resectar::phantom::NeoHookean;
using resectar::prep::QuadraticTetMesh;

namespace {

// An axis-aligned box [0, size] as 12 outward triangles.
TriMesh Box(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  TriMesh m;
  m.V.resize(8, 3);
  for (int i = 0; i < 8; ++i) m.V.row(i) << (i & 1 ? hi.x() : lo.x()), (i & 2 ? hi.y() : lo.y()), (i & 4 ? hi.z() : lo.z());
  m.F.resize(12, 3);
  m.F << 0, 2, 1, 1, 2, 3,  // z = lo
      4, 5, 6, 5, 7, 6,     // z = hi
      0, 1, 4, 1, 5, 4,     // y = lo
      2, 6, 3, 3, 6, 7,     // y = hi
      0, 4, 2, 2, 4, 6,     // x = lo
      1, 3, 5, 3, 7, 5;     // x = hi
  return m;
}

bool HaveTools() { return !resectar::base::FindProgram("tetgen").empty() && !resectar::base::FindProgram("ccx").empty(); }

fs::path WorkDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("resectar-calculix-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

std::vector<int> NodesWhere(const QuadraticTetMesh& m, const std::function<bool(const Eigen::Vector3d&)>& f) {
  std::vector<int> out;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (f(m.V.row(i).transpose())) out.push_back(static_cast<int>(i));
  return out;
}

}  // namespace

TEST(Calculix, QuadraticTetsAreInC3D10OrderWithRegions) {
  if (!HaveTools()) GTEST_SKIP() << "tetgen or ccx missing (scripts/setup.sh installs them)";
  const TriMesh outer = Box({0, 0, 0}, {20, 20, 20}), inner = Box({7, 7, 7}, {13, 13, 13});
  resectar::prep::TetgenOptions o;
  o.max_volume_mm3 = 8.0;
  const QuadraticTetMesh m = resectar::prep::RunTetgenQuadratic(outer, {inner}, "boxes", o, false, WorkDir("order"));
  ASSERT_GT(m.T.rows(), 100);
  double volume = 0.0, inner_volume = 0.0;
  for (Eigen::Index t = 0; t < m.T.rows(); ++t) {
    Eigen::Matrix3d D;
    for (int k = 0; k < 3; ++k) D.col(k) = (m.V.row(m.T(t, k + 1)) - m.V.row(m.T(t, 0))).transpose();
    const double v = D.determinant() / 6.0;
    ASSERT_GT(v, 0.0) << "element " << t;
    volume += v;
    for (int e = 0; e < 6; ++e) {  // CalculiX's midside order: (1-2), (2-3), (3-1), (1-4), (2-4), (3-4)
      const Eigen::Vector3d mid = 0.5 * (m.V.row(m.T(t, resectar::prep::kC3D10Edges[e][0])) +
                                         m.V.row(m.T(t, resectar::prep::kC3D10Edges[e][1])))
                                            .transpose();
      ASSERT_LT((m.V.row(m.T(t, 4 + e)).transpose() - mid).norm(), 1e-9) << "element " << t << " slot " << e;
    }
    const Eigen::Vector3d c = 0.25 * (m.V.row(m.T(t, 0)) + m.V.row(m.T(t, 1)) + m.V.row(m.T(t, 2)) + m.V.row(m.T(t, 3))).transpose();
    const bool inside = (c.array() > 7).all() && (c.array() < 13).all();
    ASSERT_EQ(m.region[t], inside ? 1 : 0) << "element " << t;  // conforming: the inner box is its own region
    if (m.region[t] == 1) inner_volume += v;
  }
  EXPECT_NEAR(volume, 8000.0, 1e-6);
  EXPECT_NEAR(inner_volume, 216.0, 1e-6);
}

TEST(Calculix, VolumeChangeOfAffineFields) {
  if (!HaveTools()) GTEST_SKIP() << "tetgen or ccx missing";
  resectar::prep::TetgenOptions o;
  o.max_volume_mm3 = 50.0;
  const QuadraticTetMesh m = resectar::prep::RunTetgenQuadratic(Box({0, 0, 0}, {10, 10, 10}), {}, "box", o, false, WorkDir("affine"));
  EXPECT_LT(resectar::phantom::VolumeChange(m, Eigen::MatrixX3d::Zero(m.V.rows(), 3)).maxCoeff(), 1e-12);
  Eigen::Matrix3d A;
  A << 1.1, 0.05, 0, 0, 0.95, 0.02, 0.01, 0, 1.02;
  const Eigen::MatrixX3d u = m.V * (A - Eigen::Matrix3d::Identity()).transpose();
  const Eigen::VectorXd dj = resectar::phantom::VolumeChange(m, u);
  EXPECT_NEAR(dj.minCoeff(), std::abs(A.determinant() - 1.0), 1e-12);
  EXPECT_NEAR(dj.maxCoeff(), std::abs(A.determinant() - 1.0), 1e-12);
}

// A 10 mm block stretched 20 % along x, free laterally (symmetry planes x = 0, y = 0, z = 0).
// CalculiX's neo-Hookean law W = C10 (J^(−2/3) I₁ − 3) + (J − 1)² / D1 in uniaxial stress: the
// lateral stretch μ makes ∂W/∂μ = 0, and the nominal stress is ∂W/∂λ; the reaction on the face
// is that stress times the undeformed area.
TEST(Calculix, NeoHookeanUniaxialStretchMatchesTheClosedForm) {
  if (!HaveTools()) GTEST_SKIP() << "tetgen or ccx missing";
  const double L = 10.0, lambda = 1.2;
  resectar::prep::TetgenOptions o;
  o.max_volume_mm3 = 20.0;
  const QuadraticTetMesh m = resectar::prep::RunTetgenQuadratic(Box({0, 0, 0}, {L, L, L}), {}, "block", o, false, WorkDir("uniaxial"));
  NeoHookean mat{"BLOCK", 10.0, 0.45, 1000.0};
  CcxLoadCase load;
  load.materials = {mat};
  for (int i : NodesWhere(m, [](const Eigen::Vector3d& x) { return std::abs(x.x()) < 1e-9; })) load.prescribed.push_back({i, 0, 0.0});
  for (int i : NodesWhere(m, [](const Eigen::Vector3d& x) { return std::abs(x.y()) < 1e-9; })) load.prescribed.push_back({i, 1, 0.0});
  for (int i : NodesWhere(m, [](const Eigen::Vector3d& x) { return std::abs(x.z()) < 1e-9; })) load.prescribed.push_back({i, 2, 0.0});
  load.reaction_nodes = NodesWhere(m, [&](const Eigen::Vector3d& x) { return std::abs(x.x() - L) < 1e-9; });
  for (int i : load.reaction_nodes) load.prescribed.push_back({i, 0, (lambda - 1.0) * L});
  const auto r = resectar::phantom::RunCalculix(m, load, {}, WorkDir("uniaxial"));
  // The closed form.
  const double C10 = mat.C10_mpa(), D1 = mat.D1_per_mpa();
  auto W = [&](double l, double t) {
    const double J = l * t * t;
    return C10 * (std::pow(J, -2.0 / 3.0) * (l * l + 2 * t * t) - 3.0) + (J - 1) * (J - 1) / D1;
  };
  auto dW_dt = [&](double t) { return (W(lambda, t + 1e-7) - W(lambda, t - 1e-7)) / 2e-7; };
  double lo = 0.5, hi = 1.2;  // the lateral stretch: ∂W/∂t = 0 (bisection; dW/dt rises with t)
  for (int i = 0; i < 200; ++i) ((dW_dt(0.5 * (lo + hi)) > 0) ? hi : lo) = 0.5 * (lo + hi);
  const double t = 0.5 * (lo + hi);
  const double P = (W(lambda + 1e-7, t) - W(lambda - 1e-7, t)) / 2e-7;  // nominal stress [MPa]
  const double expected_force = P * L * L;
  std::printf("uniaxial 20 %%: ccx reaction %.6f N, closed form %.6f N (%+.3f %%), lateral stretch %.5f; %d C3D10, %d increments\n",
              r.reaction_n.x(), expected_force, 100.0 * (r.reaction_n.x() / expected_force - 1.0), t,
              static_cast<int>(m.T.rows()), r.increments);
  // A homogeneous stretch is in the quadratic elements' span: only the solver's tolerance remains (0.1 %).
  EXPECT_NEAR(r.reaction_n.x(), expected_force, 1e-3 * expected_force) << "lateral stretch " << t;
  EXPECT_NEAR(r.reaction_n.y(), 0.0, 1e-3 * expected_force);
  // The lateral faces contract by t.
  for (int i : NodesWhere(m, [&](const Eigen::Vector3d& x) { return std::abs(x.y() - L) < 1e-9; }))
    EXPECT_NEAR(r.displacement_mm(i, 1), (t - 1.0) * L, 2e-3 * L);
  EXPECT_LT(r.relative_residual, 1e-2);
  EXPECT_GE(r.increments, 1);
}

// A 10×10×40 mm column on a frictionless base (symmetry planes x = 0 and y = 0 hold it), under
// its own weight, stiff enough that strains stay below 1e-3: the top settles ρ g H² / 2E. With
// ν = 0 that linear solution (σ_zz = −ρ g (H − z), no lateral strain) is exact for the roller
// base; with ν > 0 the base's u_z = 0 would clash with the bar's Poisson bulge (u_z gains
// ν ρ g (x² + y²) / 2E) and there is no closed form.
TEST(Calculix, ColumnUnderItsOwnWeightMatchesTheSmallStrainLimit) {
  if (!HaveTools()) GTEST_SKIP() << "tetgen or ccx missing";
  const double H = 40.0, E_kpa = 1000.0, rho = 1000.0, g = 9810.0;
  resectar::prep::TetgenOptions o;
  o.max_volume_mm3 = 20.0;
  const QuadraticTetMesh m = resectar::prep::RunTetgenQuadratic(Box({0, 0, 0}, {10, 10, H}), {}, "column", o, false, WorkDir("gravity"));
  CcxLoadCase load;
  load.materials = {NeoHookean{"COLUMN", E_kpa, 0.0, rho}};
  for (int i : NodesWhere(m, [](const Eigen::Vector3d& x) { return std::abs(x.z()) < 1e-9; })) load.prescribed.push_back({i, 2, 0.0});
  for (int i : NodesWhere(m, [](const Eigen::Vector3d& x) { return std::abs(x.x()) < 1e-9; })) load.prescribed.push_back({i, 0, 0.0});
  for (int i : NodesWhere(m, [](const Eigen::Vector3d& x) { return std::abs(x.y()) < 1e-9; })) load.prescribed.push_back({i, 1, 0.0});
  load.gravity_mm_s2 = {0, 0, -g};
  load.initial_increment = 1.0;
  const auto r = resectar::phantom::RunCalculix(m, load, {}, WorkDir("gravity"));
  const double expected = -rho * 1e-12 * g * H * H / (2.0 * E_kpa * 1e-3);  // [mm]
  double top_mean = 0.0;
  const auto top = NodesWhere(m, [&](const Eigen::Vector3d& x) { return std::abs(x.z() - H) < 1e-9; });
  for (int i : top) top_mean += r.displacement_mm(i, 2) / top.size();
  std::printf("self-weight: top settles %.6f mm (mean of %zu nodes), closed form %.6f mm (%+.3f %%)\n", top_mean, top.size(),
              expected, 100.0 * (top_mean / expected - 1.0));
  for (int i : NodesWhere(m, [&](const Eigen::Vector3d& x) { return std::abs(x.z() - H) < 1e-9; }))
    EXPECT_NEAR(r.displacement_mm(i, 2), expected, 0.005 * std::abs(expected));  // the nonlinear law at 5e-4 strain: 0.5 %
  EXPECT_LT(resectar::phantom::VolumeChange(m, r.displacement_mm).maxCoeff(), 1e-3);
}

// The quadratic shape functions reproduce any quadratic field: the interpolation of the truth
// displacement at surface points is exact for it.
TEST(Calculix, InterpolationIsExactForQuadraticFields) {
  if (!HaveTools()) GTEST_SKIP() << "tetgen or ccx missing";
  resectar::prep::TetgenOptions o;
  o.max_volume_mm3 = 30.0;
  const QuadraticTetMesh m = resectar::prep::RunTetgenQuadratic(Box({0, 0, 0}, {10, 12, 8}), {}, "box", o, false, WorkDir("interp"));
  auto field = [](const Eigen::Vector3d& x) {
    return Eigen::Vector3d(0.01 * x.x() * x.y() - 0.2 * x.z(), 0.003 * x.z() * x.z() + 0.1, -0.02 * x.x() * x.x() + 0.05 * x.y());
  };
  Eigen::MatrixX3d nodal(m.V.rows(), 3);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) nodal.row(i) = field(m.V.row(i).transpose()).transpose();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(0, 10), uy(0, 12), uz(0, 8);
  Eigen::MatrixX3d points(200, 3);
  for (int i = 0; i < 200; ++i) points.row(i) << ux(rng), uy(rng), uz(rng);
  const Eigen::MatrixX3d u = resectar::phantom::InterpolateDisplacement(m, nodal, points);
  for (int i = 0; i < 200; ++i) ASSERT_LT((u.row(i).transpose() - field(points.row(i).transpose())).norm(), 1e-9) << i;
  for (int k = 0; k < 10; ++k) {  // partition of unity
    Eigen::Vector4d L(0.1 * k, 0.05, 0.3, 0.0);
    L[3] = 1.0 - L[0] - L[1] - L[2];
    EXPECT_NEAR(resectar::phantom::QuadraticTetShape(L).sum(), 1.0, 1e-12);
  }
}

// A coarse kidney-sized simulation (10 mm elements, seconds): it converges, keeps its volume
// (|J − 1| p95 < 0.05, the evaluate bound), moves the pushed patch by the drawn depth, and the
// push is local: the surface near the tool moves more than far from it. Without gravity here:
// a soft kidney's sag under its own weight (mm) would hide the push's locality.
TEST(Calculix, CoarseKidneyTruthIsPlausible) {
  if (!HaveTools()) GTEST_SKIP() << "tetgen or ccx missing";
  TriMesh organ = resectar::geometry::MakeKidneyBean({55, 35, 22.5}, 3);
  organ.V.col(2).array() -= organ.V.col(2).minCoeff();
  Eigen::MatrixX3d normals = Eigen::MatrixX3d::Zero(organ.V.rows(), 3);
  for (Eigen::Index f = 0; f < organ.F.rows(); ++f) {
    const Eigen::Vector3d a = organ.V.row(organ.F(f, 0)), b = organ.V.row(organ.F(f, 1)), c = organ.V.row(organ.F(f, 2));
    const Eigen::Vector3d n = (b - a).cross(c - a);
    for (int k = 0; k < 3; ++k) normals.row(organ.F(f, k)) += n.transpose();
  }
  normals.rowwise().normalize();
  const std::vector<TriMesh> tumours = {resectar::geometry::MakeIcosphere(2, 5.0, {-15, 0, 30})};
  resectar::phantom::FemTruthOptions o;
  o.element_size_mm = 10.0;
  o.gravity = false;
  std::mt19937 rng(11);
  const auto t = resectar::phantom::SimulateFemTruth(organ, normals, tumours, o, rng, WorkDir("kidney"));
  std::printf("coarse kidney: %d C3D10, %d increments, %d iterations, mesh %.1f s, solve %.1f s; |J-1| p95 %.4f, "
              "residual %.2e, surface max %.2f mm, tumour %.2f mm\n",
              static_cast<int>(t.mesh.T.rows()), t.solve.increments, t.solve.iterations, t.seconds_mesh, t.seconds_solve,
              t.checks["truth_volume_change"]["p95"].get<double>(), t.checks["truth_equilibrium_residual"].get<double>(),
              t.checks["truth_surface_displacement_mm"]["max"].get<double>(),
              t.checks["truth_tumour_displacement_mm"]["max"].get<double>());
  EXPECT_LT(t.checks["truth_volume_change"]["p95"].get<double>(), 0.05);
  EXPECT_LT(t.checks["truth_equilibrium_residual"].get<double>(), 0.01);
  ASSERT_EQ(t.drawn["tools"].size(), 1u);
  const auto& tool = t.drawn["tools"][0];
  const double depth = tool["depth_mm"].get<double>();
  const Eigen::Vector3d centre(tool["centre_mm"][0].get<double>(), tool["centre_mm"][1].get<double>(), tool["centre_mm"][2].get<double>());
  double near = 0, far = 0;
  int n_near = 0, n_far = 0;
  for (Eigen::Index v = 0; v < organ.V.rows(); ++v) {
    const double d = (organ.V.row(v).transpose() - centre).norm(), u = t.organ_displacement_mm.row(v).norm();
    if (d < 8) near += u, ++n_near;
    if (d > 50 && organ.V(v, 2) > 10) far += u, ++n_far;  // away from the tool and above the clamped base
  }
  ASSERT_GT(n_near, 0);
  ASSERT_GT(n_far, 0);
  near /= n_near;
  far /= n_far;
  // The surface under the tool went in with it. At 10 mm elements the rounded 5–10 mm tip touches
  // one or two nodes and the surface points between them are interpolated, so the surface within
  // 8 mm moves a third of the depth on average (measured 0.39), its deepest point 0.77 of it.
  EXPECT_GT(near, 0.3 * depth);
  EXPECT_GT(near, 2.0 * far);    // and the push is local
  EXPECT_GT(t.checks["truth_surface_displacement_mm"]["max"].get<double>(), depth * 0.6);
}
