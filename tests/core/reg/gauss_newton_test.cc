// Our Gauss-Newton loop on a small registration-shaped problem (grid FEM, embedded surface
// points pulled towards bent targets in SfM units, StVK regularisation, unknown scale):
// monotone descent, and the same minimum as Ceres' own Levenberg-Marquardt.
#include "core/reg/gauss_newton.h"

#include <cmath>
#include <memory>

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include "core/reg/terms.h"
#include "fem/grid_model.h"
#include "fem/stvk.h"

namespace resectar::reg {
namespace {

struct ToyProblem {
  fem::GridModel grid = fem::BuildGridModel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(24.0), 6.0,
                                            [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return true; });
  std::unique_ptr<fem::StvkModel> model;
  std::vector<Eigen::Vector3d> nodes;
  double s = 1.8;  // initial guess; the targets are at s = 2
  ceres::Problem problem;

  explicit ToyProblem(double lambda) {
    model = std::make_unique<fem::StvkModel>(grid.V, grid.T, Eigen::VectorXd::Constant(1, 7.0),
                                             Eigen::VectorXd::Constant(1, 0.43));
    for (Eigen::Index i = 0; i < grid.V.rows(); ++i) nodes.push_back(grid.V.row(i).transpose());
    for (auto& x : nodes) problem.AddParameterBlock(x.data(), 3);
    problem.AddParameterBlock(&s, 1);
    // Surface points on the top face and one side, bent by up to 1 mm.
    Eigen::MatrixX3d P(0, 3);
    std::vector<Eigen::Vector3d> pts;
    for (int i = 0; i <= 8; ++i)
      for (int j = 0; j <= 8; ++j) {
        pts.emplace_back(3.0 * i, 3.0 * j, 24.0);
        pts.emplace_back(3.0 * i, 0.0, 3.0 * j);
      }
    P.resize(static_cast<Eigen::Index>(pts.size()), 3);
    for (std::size_t k = 0; k < pts.size(); ++k) P.row(k) = pts[k].transpose();
    const fem::Embedding e = fem::EmbedTrilinear(grid, P);
    for (Eigen::Index r = 0; r < e.W.rows(); ++r) {
      NodeCombination c;
      for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(e.W, r); it; ++it) {
        c.nodes.push_back(static_cast<int>(it.col()));
        c.weights.push_back(it.value());
      }
      const Eigen::Vector3d p = P.row(r).transpose();
      const Eigen::Vector3d target = (p + Eigen::Vector3d(0, 0, 1.0 * std::sin(p.x() / 8.0))) / 2.0;  // SfM units
      std::vector<double*> blocks;
      for (int k : c.nodes) blocks.push_back(nodes[k].data());
      blocks.push_back(&s);
      for (const Eigen::Vector3d n : {Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), Eigen::Vector3d::UnitZ()}) {
        problem.AddResidualBlock(PointToPlaneCost(c, n, target, 2.0).release(), PseudoL1Loss(1e-3).release(), blocks);
      }
    }
    for (int t = 0; t < model->num_tets(); ++t) {
      std::vector<double*> blocks;
      for (int m = 0; m < 4; ++m) blocks.push_back(nodes[grid.T(t, m)].data());
      problem.AddResidualBlock(StvkTetCost(*model, t).release(),
                               new ceres::ScaledLoss(nullptr, lambda, ceres::TAKE_OWNERSHIP), blocks);
    }
  }
};

TEST(GaussNewton, DescendsMonotonicallyToCeresLevenbergMarquardtsMinimum) {
  ToyProblem ours(0.05);
  GaussNewtonOptions o;
  o.max_iterations = 50;
  o.function_tolerance = 1e-12;
  const GaussNewtonResult r = MinimiseGaussNewton(&ours.problem, o);
  ASSERT_FALSE(r.iterations.empty()) << r.message;
  double previous = r.initial_cost;
  for (const auto& it : r.iterations) {
    EXPECT_LE(it.cost, previous);
    previous = it.cost;
  }
  EXPECT_LT(r.final_cost, 0.05 * r.initial_cost);
  EXPECT_NEAR(ours.s, 2.0, 0.05);  // the scale is recovered with the shape

  ToyProblem theirs(0.05);
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.function_tolerance = 1e-14;
  so.gradient_tolerance = 1e-14;
  so.parameter_tolerance = 1e-14;
  so.max_num_iterations = 200;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &theirs.problem, &summary);
  EXPECT_NEAR(r.final_cost, summary.final_cost, 1e-4 * summary.final_cost + 1e-9);
  EXPECT_NEAR(ours.s, theirs.s, 1e-3);
  double max_node = 0;
  for (std::size_t k = 0; k < ours.nodes.size(); ++k) max_node = std::max(max_node, (ours.nodes[k] - theirs.nodes[k]).norm());
  EXPECT_LT(max_node, 0.02);  // [mm]
}

}  // namespace
}  // namespace resectar::reg
