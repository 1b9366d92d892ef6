#include "core/reg/gauss_newton.h"

#include <chrono>
#include <cmath>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <ceres/ceres.h>

#include "core/base/options.h"

namespace resectar::reg {

bool GaussNewtonOptions::Check() const {
  RESECTAR_CHECK_OPTION(max_iterations >= 1 && function_tolerance >= 0);
  RESECTAR_CHECK_OPTION(armijo > 0 && armijo < 0.5 && max_halvings >= 1 && damping >= 0);
  return true;
}

namespace {

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

GaussNewtonResult MinimiseGaussNewton(ceres::Problem* problem, const GaussNewtonOptions& options) {
  base::CheckOptions(options, "Gauss-Newton");
  GaussNewtonResult result;
  std::vector<double*> blocks;
  problem->GetParameterBlocks(&blocks);
  std::vector<int> sizes, offsets;
  int n = 0;
  for (double* b : blocks) {
    offsets.push_back(n);
    sizes.push_back(problem->ParameterBlockSize(b));
    n += sizes.back();
  }
  auto get = [&](Eigen::VectorXd* x) {
    x->resize(n);
    for (std::size_t i = 0; i < blocks.size(); ++i)
      for (int k = 0; k < sizes[i]; ++k) (*x)[offsets[i] + k] = blocks[i][k];
  };
  auto set = [&](const Eigen::VectorXd& x) {
    for (std::size_t i = 0; i < blocks.size(); ++i)
      for (int k = 0; k < sizes[i]; ++k) blocks[i][k] = x[offsets[i] + k];
  };
  ceres::Problem::EvaluateOptions eval;
  eval.apply_loss_function = true;
  auto cost_at = [&](bool* ok) {
    double c = 0.0;
    *ok = problem->Evaluate(eval, &c, nullptr, nullptr, nullptr);
    return c;
  };
  Eigen::VectorXd x;
  get(&x);
  bool ok = false;
  double cost = cost_at(&ok);
  if (!ok) {
    result.message = "the energy cannot be evaluated at the initial state";
    return result;
  }
  result.initial_cost = result.final_cost = cost;
  for (int it = 0; it < options.max_iterations; ++it) {
    auto t0 = std::chrono::steady_clock::now();
    std::vector<double> residuals, gradient;
    ceres::CRSMatrix crs;
    problem->Evaluate(eval, &cost, &residuals, &gradient, &crs);
    // Jᵀ J from Ceres' row-compressed Jacobian.
    Eigen::Map<const Eigen::SparseMatrix<double, Eigen::RowMajor>> J(
        crs.num_rows, crs.num_cols, static_cast<Eigen::Index>(crs.values.size()), crs.rows.data(), crs.cols.data(),
        crs.values.data());
    Eigen::SparseMatrix<double> H = (J.transpose() * J).pruned();
    const Eigen::Map<const Eigen::VectorXd> g(gradient.data(), n);  // = Jᵀ r
    result.seconds_evaluate += Seconds(t0);
    t0 = std::chrono::steady_clock::now();
    double max_diag = 0.0;
    for (int k = 0; k < n; ++k) max_diag = std::max(max_diag, H.coeff(k, k));
    for (int k = 0; k < n; ++k) H.coeffRef(k, k) += options.damping * std::max(max_diag, 1e-30);
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(H);
    if (ldlt.info() != Eigen::Success) {
      result.message = "the Gauss-Newton system is singular (unconstrained unknowns?)";
      return result;
    }
    const Eigen::VectorXd delta = ldlt.solve(-g);
    result.seconds_solve += Seconds(t0);
    const double slope = g.dot(delta);
    if (!(slope < 0)) {
      result.converged = true;
      result.message = "no descent direction left";
      break;
    }
    // Backtracking.
    double alpha = 1.0, trial = cost;
    bool accepted = false;
    for (int h = 0; h < options.max_halvings; ++h, alpha *= 0.5) {
      set(x + alpha * delta);
      bool valid = false;
      trial = cost_at(&valid);
      if (valid && trial <= cost + options.armijo * alpha * slope) {
        accepted = true;
        break;
      }
    }
    if (!accepted) {
      set(x);
      result.converged = true;
      result.message = "the line search found no decrease (at a minimum)";
      break;
    }
    x += alpha * delta;
    result.iterations.push_back({trial, alpha});
    const double decrease = (cost - trial) / std::max(cost, 1e-300);
    cost = trial;
    result.final_cost = cost;
    if (decrease < options.function_tolerance) {
      result.converged = true;
      result.message = "converged (relative decrease " + std::to_string(decrease) + ")";
      break;
    }
  }
  if (result.message.empty()) result.message = "stopped after " + std::to_string(options.max_iterations) + " iterations";
  return result;
}

}  // namespace resectar::reg
