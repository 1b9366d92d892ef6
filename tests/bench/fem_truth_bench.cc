// The phantoms' CalculiX truth (issue 11): the time of a simulated intra-operative state of a
// kidney-sized organ (110×70×45 mm bean, two tumours, gravity, clamped base, one tool push) at an
// element size, and the mesh convergence: the tumours' displacements at 5 mm against one finer
// size (must differ by < 0.2 mm). Not in CI (minutes per solve).
#include <Eigen/Geometry>
#include <benchmark/benchmark.h>

#include <filesystem>
#include <random>

#include "core/geometry/shapes.h"
#include "core/geometry/surface_repair.h"
#include "core/phantom/fem_truth.h"

namespace {

namespace fs = std::filesystem;
using resectar::geometry::TriMesh;

struct Organ {
  TriMesh organ;
  Eigen::MatrixX3d normals;
  std::vector<TriMesh> tumours;
};

Organ MakeOrgan() {
  Organ o;
  o.organ = resectar::geometry::MakeKidneyBean({55, 35, 22.5}, 4);
  o.organ.V.col(2).array() -= o.organ.V.col(2).minCoeff();  // resting on z = 0
  o.normals = Eigen::MatrixX3d::Zero(o.organ.V.rows(), 3);
  for (Eigen::Index f = 0; f < o.organ.F.rows(); ++f) {
    const Eigen::Vector3d a = o.organ.V.row(o.organ.F(f, 0)), b = o.organ.V.row(o.organ.F(f, 1)), c = o.organ.V.row(o.organ.F(f, 2));
    const Eigen::Vector3d n = (b - a).cross(c - a);
    for (int k = 0; k < 3; ++k) o.normals.row(o.organ.F(f, k)) += n.transpose();
  }
  o.normals.rowwise().normalize();
  o.tumours = {resectar::geometry::MakeIcosphere(2, 4.0, {-20, 5, 33}), resectar::geometry::MakeIcosphere(2, 3.0, {25, 0, 35})};
  return o;
}

resectar::phantom::FemTruth Solve(const Organ& o, double h, int threads) {
  resectar::phantom::FemTruthOptions opt;
  opt.element_size_mm = h;
  opt.solver.threads = threads;
  opt.solver.timeout_s = 3600;
  std::mt19937 rng(7);
  const fs::path work = fs::temp_directory_path() / ("resectar-bench-fem-truth-" + std::to_string(h));
  return resectar::phantom::SimulateFemTruth(o.organ, o.normals, o.tumours, opt, rng, work);
}

void BM_FemTruth(benchmark::State& state) {
  const Organ o = MakeOrgan();
  const double h = state.range(0) / 10.0;
  resectar::phantom::FemTruth t;
  for (auto _ : state) t = Solve(o, h, static_cast<int>(state.range(1)));
  state.counters["elements"] = static_cast<double>(t.mesh.T.rows());
  state.counters["nodes"] = static_cast<double>(t.mesh.V.rows());
  state.counters["s_mesh"] = t.seconds_mesh;
  state.counters["s_solve"] = t.seconds_solve;
  state.counters["increments"] = t.solve.increments;
  state.counters["iterations"] = t.solve.iterations;
  state.counters["residual"] = t.solve.relative_residual;
  state.counters["dJ_p95"] = t.checks["truth_volume_change"]["p95"].get<double>();
  state.counters["surface_disp_max_mm"] = t.checks["truth_surface_displacement_mm"]["max"].get<double>();
  state.counters["tumour_disp_max_mm"] = t.checks["truth_tumour_displacement_mm"]["max"].get<double>();
}
BENCHMARK(BM_FemTruth)->Args({50, 1})->Args({50, 2})->Unit(benchmark::kSecond)->Iterations(1);

// Mesh convergence: the tumour centroids' displacement at 5 mm and at 4 mm elements.
void BM_FemTruthMeshConvergence(benchmark::State& state) {
  const Organ o = MakeOrgan();
  double worst = 0.0;
  for (auto _ : state) {
    const auto coarse = Solve(o, 5.0, 2), fine = Solve(o, state.range(0) / 10.0, 2);
    for (std::size_t i = 0; i < coarse.tumour_displacements_mm.size(); ++i) {
      const Eigen::Vector3d a = coarse.tumour_displacements_mm[i].colwise().mean(), b = fine.tumour_displacements_mm[i].colwise().mean();
      worst = std::max(worst, (a - b).norm());
    }
    state.counters["fine_elements"] = static_cast<double>(fine.mesh.T.rows());
    state.counters["s_fine_solve"] = fine.seconds_solve;
  }
  state.counters["tumour_disp_change_mm"] = worst;  // target < 0.2 mm
}
BENCHMARK(BM_FemTruthMeshConvergence)->Arg(40)->Unit(benchmark::kSecond)->Iterations(1);

}  // namespace
