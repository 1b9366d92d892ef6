#include "core/reg/gauss_newton.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include <Eigen/Core>
#include <ceres/ceres.h>
#include <cholmod.h>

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

// Solves (JᵀJ + βI) δ = −g, β = damping · max diag(JᵀJ) (raised tenfold until the matrix is
// positive definite, at most 6 times).
bool SolveNormalEquations(ceres::CRSMatrix& crs, const Eigen::Ref<const Eigen::VectorXd>& g, double damping,
                          Eigen::VectorXd* delta) {
  const int n = crs.num_cols;
  double max_diag = 0.0;
  {
    Eigen::VectorXd diag = Eigen::VectorXd::Zero(n);
    for (std::size_t k = 0; k < crs.values.size(); ++k) diag[crs.cols[k]] += crs.values[k] * crs.values[k];
    max_diag = std::max(diag.maxCoeff(), 1e-30);
  }
  cholmod_common common;
  cholmod_start(&common);
  common.print = 0;
  cholmod_sparse A{};
  A.nrow = static_cast<std::size_t>(n);
  A.ncol = static_cast<std::size_t>(crs.num_rows);
  A.nzmax = crs.values.size();
  A.p = crs.rows.data();
  A.i = crs.cols.data();
  A.x = crs.values.data();
  A.stype = 0;  // unsymmetric: CHOLMOD factorises A Aᵀ
  A.itype = CHOLMOD_INT;
  A.xtype = CHOLMOD_REAL;
  A.dtype = CHOLMOD_DOUBLE;
  A.sorted = 0;
  A.packed = 1;
  bool ok = false;
  const auto ta = std::chrono::steady_clock::now();
  cholmod_factor* L = cholmod_analyze(&A, &common);
  if (getenv("RESECTAR_PROFILE")) fprintf(stderr, "analyze %.3f ordering %d\n", Seconds(ta), common.selected);
  if (L) {
    double beta[2] = {std::max(damping, 1e-15) * max_diag, 0.0};
    for (int attempt = 0; attempt < 6 && !ok; ++attempt, beta[0] *= 10.0) {
      if (cholmod_factorize_p(&A, beta, nullptr, 0, L, &common) && L->minor == L->n) ok = true;
    }
  }
  if (ok) {
    cholmod_dense* b = cholmod_zeros(static_cast<std::size_t>(n), 1, CHOLMOD_REAL, &common);
    double* bx = static_cast<double*>(b->x);
    for (int k = 0; k < n; ++k) bx[k] = -g[k];
    cholmod_dense* x = cholmod_solve(CHOLMOD_A, L, b, &common);
    if (x) {
      *delta = Eigen::Map<const Eigen::VectorXd>(static_cast<const double*>(x->x), n);
      ok = delta->allFinite();
      cholmod_free_dense(&x, &common);
    } else {
      ok = false;
    }
    cholmod_free_dense(&b, &common);
  }
  if (L) cholmod_free_factor(&L, &common);
  cholmod_finish(&common);
  return ok;
}

}  // namespace

GaussNewtonResult MinimiseGaussNewton(ceres::Problem* problem, const GaussNewtonOptions& options) {
  base::CheckOptions(options, "Gauss-Newton");
  GaussNewtonResult result;
  // Constant blocks (e.g. a fixed scale) are left out of the Jacobian: Ceres treats blocks not
  // listed in EvaluateOptions::parameter_blocks as constant.
  std::vector<double*> all, blocks;
  problem->GetParameterBlocks(&all);
  for (double* b : all) {
    if (!problem->IsParameterBlockConstant(b)) blocks.push_back(b);
  }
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
  eval.parameter_blocks = blocks;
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
    // The normal equations (JᵀJ + βI) δ = −Jᵀr by CHOLMOD's supernodal Cholesky, straight from
    // Ceres' row-compressed J: its rows are the columns of Jᵀ, so J is passed as the
    // column-compressed Jᵀ and CHOLMOD factorises Jᵀ(Jᵀ)ᵀ = JᵀJ without forming it. (Eigen's
    // simplicial LDLT took about 1.3 s on the default phantom's 4.7k unknowns; this about 0.05 s.)
    const Eigen::Map<const Eigen::VectorXd> g(gradient.data(), n);  // = Jᵀ r
    result.seconds_evaluate += Seconds(t0);
    t0 = std::chrono::steady_clock::now();
    Eigen::VectorXd delta;
    if (!SolveNormalEquations(crs, g, options.damping, &delta)) {
      result.message = "the Gauss-Newton system is singular (unconstrained unknowns?)";
      return result;
    }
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
