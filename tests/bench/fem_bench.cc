// StVK assembly at FEM sizes of DESIGN.md §5 (target: energy + gradient + Jacobian ≤ 5 ms at
// 10k tets). Box-shaped grid models with a random deformed state.
#include <cmath>
#include <memory>
#include <random>

#include <benchmark/benchmark.h>

#include "fem/grid_model.h"
#include "fem/stvk.h"

namespace resectar::fem {
namespace {

struct Fixture {
  GridModel grid;
  std::unique_ptr<StvkModel> model;
  Eigen::MatrixX3d X;
};

Fixture Make(int target_tets) {
  const int side = std::max(1, static_cast<int>(std::round(std::cbrt(target_tets / 6.0))));
  Fixture f;
  f.grid = BuildGridModel(Eigen::Vector3d::Constant(3.0), Eigen::Vector3d::Constant(6.0 * side - 3.0),
                          6.0, [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return true; });
  f.model = std::make_unique<StvkModel>(f.grid.V, f.grid.T, Eigen::VectorXd::Constant(1, 7.0),
                                        Eigen::VectorXd::Constant(1, 0.43));
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  f.X = f.grid.V;
  for (Eigen::Index i = 0; i < f.X.size(); ++i) f.X.data()[i] += u(rng);
  return f;
}

void BM_EnergyGradient(benchmark::State& state) {
  const Fixture f = Make(static_cast<int>(state.range(0)));
  Eigen::VectorXd g;
  for (auto _ : state) benchmark::DoNotOptimize(f.model->EnergyAndGradient(f.X, &g));
  state.counters["tets"] = f.model->num_tets();
}
void BM_Hessian(benchmark::State& state) {
  const Fixture f = Make(static_cast<int>(state.range(0)));
  Eigen::SparseMatrix<double> H;
  for (auto _ : state) f.model->Hessian(f.X, &H);
  state.counters["tets"] = f.model->num_tets();
}
void BM_ResidualJacobian(benchmark::State& state) {
  const Fixture f = Make(static_cast<int>(state.range(0)));
  Eigen::VectorXd r;
  Eigen::SparseMatrix<double, Eigen::RowMajor> J;
  for (auto _ : state) f.model->Residuals(f.X, &r, &J);
  state.counters["tets"] = f.model->num_tets();
}
// What one Gauss-Newton evaluation needs: energy, gradient and the residual Jacobian.
void BM_EnergyGradientJacobian(benchmark::State& state) {
  const Fixture f = Make(static_cast<int>(state.range(0)));
  Eigen::VectorXd g, r;
  Eigen::SparseMatrix<double, Eigen::RowMajor> J;
  for (auto _ : state) {
    benchmark::DoNotOptimize(f.model->EnergyAndGradient(f.X, &g));
    f.model->Residuals(f.X, &r, &J);
  }
  state.counters["tets"] = f.model->num_tets();
}
BENCHMARK(BM_EnergyGradient)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Hessian)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ResidualJacobian)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_EnergyGradientJacobian)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace resectar::fem
