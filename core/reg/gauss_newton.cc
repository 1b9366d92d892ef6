#include "core/reg/gauss_newton.h"

#include <chrono>
#include <algorithm>
#include <cmath>
#include <vector>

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

// The upper triangle of JᵀJ in compressed columns, from Ceres' row-compressed J, by Gustavson's
// row-by-row accumulation (Σ_rows nnz(row)² work). Written here because Eigen's general
// sparse product (Jᵀ as a transposed row-major map) took 0.3 s on the default phantom and this
// takes a tenth of that; CHOLMOD's A·Aᵀ path was as slow.
struct UpperGram {
  std::vector<int> p, i;
  std::vector<double> x;
};

UpperGram UpperJtJ(const ceres::CRSMatrix& J) {
  const int n = J.num_cols;
  // J by columns: for column c, the rows r with J(r, c) ≠ 0 and the entry's index in J.
  std::vector<int> cp(n + 1, 0), cr(J.values.size()), ck(J.values.size());
  for (int c : J.cols) ++cp[c + 1];
  for (int c = 0; c < n; ++c) cp[c + 1] += cp[c];
  {
    std::vector<int> next(cp.begin(), cp.end() - 1);
    for (int r = 0; r < J.num_rows; ++r) {
      for (int k = J.rows[r]; k < J.rows[r + 1]; ++k) {
        const int slot = next[J.cols[k]]++;
        cr[slot] = r;
        ck[slot] = k;
      }
    }
  }
  UpperGram H;
  H.p.assign(n + 1, 0);
  std::vector<double> acc(n, 0.0);
  std::vector<int> mark(n, -1), touched;
  for (int j = 0; j < n; ++j) {
    touched.clear();
    for (int e = cp[j]; e < cp[j + 1]; ++e) {
      const int r = cr[e];
      const double v = J.values[ck[e]];
      for (int k = J.rows[r]; k < J.rows[r + 1]; ++k) {
        const int c = J.cols[k];
        if (c > j) continue;
        if (mark[c] != j) {
          mark[c] = j;
          acc[c] = 0.0;
          touched.push_back(c);
        }
        acc[c] += v * J.values[k];
      }
    }
    if (mark[j] != j) {  // keep the diagonal even when the column is empty (the damping fills it)
      mark[j] = j;
      acc[j] = 0.0;
      touched.push_back(j);
    }
    std::sort(touched.begin(), touched.end());
    for (int c : touched) {
      H.i.push_back(c);
      H.x.push_back(acc[c]);
    }
    H.p[j + 1] = static_cast<int>(H.i.size());
  }
  return H;
}

// Solves (JᵀJ + βI) δ = −g, β = damping · max diag(JᵀJ) (raised tenfold until the matrix is
// positive definite, at most 6 times), by CHOLMOD's supernodal Cholesky.
bool SolveNormalEquations(const ceres::CRSMatrix& crs, const Eigen::Ref<const Eigen::VectorXd>& g, double damping,
                          Eigen::VectorXd* delta) {
  const int n = crs.num_cols;
  UpperGram H = UpperJtJ(crs);
  double max_diag = 1e-30;
  for (int j = 0; j < n; ++j) max_diag = std::max(max_diag, H.x[H.p[j + 1] - 1]);  // the diagonal is last in its column
  cholmod_common common;
  cholmod_start(&common);
  common.print = 0;
  cholmod_sparse A{};
  A.nrow = static_cast<std::size_t>(n);
  A.ncol = static_cast<std::size_t>(n);
  A.nzmax = H.x.size();
  A.p = H.p.data();
  A.i = H.i.data();
  A.x = H.x.data();
  A.stype = 1;  // symmetric, upper triangle stored
  A.itype = CHOLMOD_INT;
  A.xtype = CHOLMOD_REAL;
  A.dtype = CHOLMOD_DOUBLE;
  A.sorted = 1;
  A.packed = 1;
  bool ok = false;
  // METIS nested dissection: on the default phantom's grid FEM its factor has 15 % fewer
  // entries than AMD's and factorises 25 % faster; AMD when CHOLMOD was built without METIS.
  common.nmethods = 1;
  common.method[0].ordering = CHOLMOD_METIS;
  cholmod_factor* L = cholmod_analyze(&A, &common);
  if (!L) {
    common.nmethods = 0;
    common.status = CHOLMOD_OK;
    L = cholmod_analyze(&A, &common);
  }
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
    // The normal equations (JᵀJ + βI) δ = −Jᵀr by CHOLMOD's supernodal Cholesky (Eigen's
    // simplicial LDLT took about 1.3 s on the default phantom's 4.7k unknowns).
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
