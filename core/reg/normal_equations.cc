#include "core/reg/normal_equations.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include <cholmod.h>

namespace resectar::reg {

struct NodeNormalEquations::Cholmod {
  cholmod_common common;
  cholmod_factor* L = nullptr;
  bool analysed = false;
  Cholmod() {
    cholmod_start(&common);
    common.print = 0;
  }
  ~Cholmod() {
    if (L) cholmod_free_factor(&L, &common);
    cholmod_finish(&common);
  }
};

NodeNormalEquations::NodeNormalEquations(int num_nodes, const std::vector<std::vector<int>>& cliques)
    : num_nodes_(num_nodes), rows_(num_nodes), chol_(std::make_unique<Cholmod>()) {
  if (num_nodes <= 0) throw std::invalid_argument("normal equations: no nodes");
  for (int b = 0; b < num_nodes; ++b) rows_[b].push_back(b);  // every diagonal block
  for (const auto& clique : cliques) {
    for (int a : clique) {
      if (a < 0 || a >= num_nodes) throw std::out_of_range("normal equations: a clique's node is out of range");
      for (int b : clique) {
        if (a < b) rows_[b].push_back(a);
      }
    }
  }
  for (auto& r : rows_) {
    std::sort(r.begin(), r.end());
    r.erase(std::unique(r.begin(), r.end()), r.end());
  }
  // Scalar column 3b+c: the off-diagonal block rows a < b (3 rows each), then the diagonal
  // block's rows 3b .. 3b+c (the upper triangle only).
  const int n = 3 * num_nodes;
  p_.assign(n + 1, 0);
  for (int b = 0; b < num_nodes; ++b) {
    const int off = static_cast<int>(rows_[b].size()) - 1;
    for (int c = 0; c < 3; ++c) {
      const int col = 3 * b + c;
      p_[col + 1] = p_[col] + 3 * off + c + 1;
    }
  }
  i_.resize(p_[n]);
  for (int b = 0; b < num_nodes; ++b) {
    const int off = static_cast<int>(rows_[b].size()) - 1;
    for (int c = 0; c < 3; ++c) {
      int k = p_[3 * b + c];
      for (int j = 0; j < off; ++j)
        for (int r = 0; r < 3; ++r) i_[k++] = 3 * rows_[b][j] + r;
      for (int r = 0; r <= c; ++r) i_[k++] = 3 * b + r;
    }
  }
  x_.assign(i_.size(), 0.0);
  b_ = Eigen::VectorXd::Zero(n);
  g_ = Eigen::VectorXd::Zero(n);
}

NodeNormalEquations::~NodeNormalEquations() = default;

void NodeNormalEquations::SetZero() {
  std::fill(x_.begin(), x_.end(), 0.0);
  b_.setZero();
  g_.setZero();
  c_ = gs_ = 0.0;
}

int NodeNormalEquations::Position(int a, int b) const {
  const auto& r = rows_[b];
  const auto it = std::lower_bound(r.begin(), r.end(), a);
  return it != r.end() && *it == a ? static_cast<int>(it - r.begin()) : -1;
}

void NodeNormalEquations::AddBlock(int a, int b, const Eigen::Matrix3d& B) {
  if (a == b) {
    for (int c = 0; c < 3; ++c) {
      double* col = &x_[p_[3 * b + c + 1] - (c + 1)];
      for (int r = 0; r <= c; ++r) col[r] += B(r, c);
    }
    return;
  }
  const bool swap = a > b;
  const int lo = swap ? b : a, hi = swap ? a : b;
  const int k = Position(lo, hi);
  if (k < 0) throw std::out_of_range("normal equations: node pair (" + std::to_string(a) + ", " + std::to_string(b) + ") is not in the pattern");
  for (int c = 0; c < 3; ++c) {
    double* col = &x_[p_[3 * hi + c] + 3 * k];
    for (int r = 0; r < 3; ++r) col[r] += swap ? B(c, r) : B(r, c);
  }
}

// y = (A + βI) x with A's upper triangle in CSC.
void NodeNormalEquations::Multiply(const Eigen::VectorXd& x, double beta, Eigen::VectorXd* y) const {
  const int n = 3 * num_nodes_;
  y->noalias() = beta * x;
  for (int j = 0; j < n; ++j) {
    double acc = 0.0;
    const double xj = x[j];
    for (int k = p_[j]; k < p_[j + 1]; ++k) {
      const int i = i_[k];
      const double v = x_[k];
      if (i == j) {
        acc += v * xj;
      } else {
        acc += v * x[i];
        (*y)[i] += v * xj;
      }
    }
    (*y)[j] += acc;
  }
}

// Preconditioned conjugate gradients on (A + βI) u = r, the preconditioner the last factor (of
// an earlier A): Eigen's ConjugateGradient wants its preconditioner as an Eigen class, which
// CHOLMOD's factor is not, so the loop is written out (it is the textbook one).
bool NodeNormalEquations::Pcg(const Eigen::VectorXd& rhs, double beta, double tolerance, int max_iterations,
                              Eigen::VectorXd* u, int* iterations) {
  const int n = 3 * num_nodes_;
  cholmod_common& cm = chol_->common;
  cholmod_dense* z_c = cholmod_zeros(static_cast<std::size_t>(n), 1, CHOLMOD_REAL, &cm);
  auto precondition = [&](const Eigen::VectorXd& r, Eigen::VectorXd* z) {
    std::copy(r.data(), r.data() + n, static_cast<double*>(z_c->x));
    cholmod_dense* sol = cholmod_solve(CHOLMOD_A, chol_->L, z_c, &cm);
    if (!sol) return false;
    *z = Eigen::Map<const Eigen::VectorXd>(static_cast<const double*>(sol->x), n);
    cholmod_free_dense(&sol, &cm);
    return true;
  };
  u->setZero(n);
  Eigen::VectorXd r = rhs, z(n), d(n), Ad(n);
  const double norm_rhs = rhs.norm();
  bool ok = norm_rhs == 0.0;
  *iterations = 0;
  if (!ok && precondition(r, &z)) {
    d = z;
    double rz = r.dot(z);
    for (int it = 0; it < max_iterations; ++it) {
      Multiply(d, beta, &Ad);
      const double dAd = d.dot(Ad);
      if (!(dAd > 0)) break;
      const double alpha = rz / dAd;
      *u += alpha * d;
      r -= alpha * Ad;
      *iterations = it + 1;
      if (r.norm() <= tolerance * norm_rhs) {
        ok = true;
        break;
      }
      if (!precondition(r, &z)) break;
      const double rz_next = r.dot(z);
      d = z + (rz_next / rz) * d;
      rz = rz_next;
    }
  }
  cholmod_free_dense(&z_c, &cm);
  return ok && u->allFinite();
}

NodeNormalEquations::Solution NodeNormalEquations::Solve(double damping, bool refactor) {
  const auto t0 = std::chrono::steady_clock::now();
  Solution out;
  const int n = 3 * num_nodes_;
  if (!refactor && factored_) {
    // The last factor as a preconditioner for this A (the same pattern, nearby values).
    double max_diag = 1e-30;
    for (int j = 0; j < n; ++j) max_diag = std::max(max_diag, x_[p_[j + 1] - 1]);
    const double beta = std::max(damping, 1e-15) * max_diag;
    Eigen::VectorXd u, w;
    int iu = 0, iw = 0;
    if (Pcg(-g_, beta, pcg_tolerance_, pcg_max_iterations_, &u, &iu) && Pcg(b_, beta, pcg_tolerance_, pcg_max_iterations_, &w, &iw)) {
      out.dx = u;
      const double schur = c_ - b_.dot(w);
      out.scale_curvature = schur;
      if (scale_free_ && schur > 1e-300) {
        out.ds = (-gs_ - b_.dot(u)) / schur;
        out.dx -= out.ds * w;
      }
      out.damping = beta;
      out.cg_iterations = iu + iw;
      out.ok = out.dx.allFinite() && std::isfinite(out.ds);
      seconds_factorise_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (out.ok) return out;
      out = Solution();
    }
    // Not converged: factorise this A.
  }
  cholmod_common& cm = chol_->common;
  cholmod_sparse A{};
  A.nrow = static_cast<std::size_t>(n);
  A.ncol = static_cast<std::size_t>(n);
  A.nzmax = x_.size();
  A.p = p_.data();
  A.i = i_.data();
  A.x = x_.data();
  A.stype = 1;
  A.itype = CHOLMOD_INT;
  A.xtype = CHOLMOD_REAL;
  A.dtype = CHOLMOD_DOUBLE;
  A.sorted = 1;
  A.packed = 1;
  if (!chol_->analysed) {
    // METIS nested dissection (as gauss_newton.cc: fewer fill-in entries than AMD on the grid
    // FEM); AMD when CHOLMOD has no METIS.
    cm.nmethods = 1;
    cm.method[0].ordering = CHOLMOD_METIS;
    chol_->L = cholmod_analyze(&A, &cm);
    if (!chol_->L) {
      cm.nmethods = 0;
      cm.status = CHOLMOD_OK;
      chol_->L = cholmod_analyze(&A, &cm);
    }
    chol_->analysed = true;
  }
  if (!chol_->L) return out;
  double max_diag = 1e-30;
  for (int j = 0; j < n; ++j) max_diag = std::max(max_diag, x_[p_[j + 1] - 1]);
  double beta[2] = {std::max(damping, 1e-15) * max_diag, 0.0};
  bool factored = false;
  for (int attempt = 0; attempt < 6 && !factored; ++attempt) {
    if (cholmod_factorize_p(&A, beta, nullptr, 0, chol_->L, &cm) && chol_->L->minor == chol_->L->n) {
      factored = true;
    } else {
      beta[0] *= 10.0;
    }
  }
  factored_ = factored;
  if (!factored) return out;
  out.damping = beta[0];
  // Two right-hand sides: −g_x and the border b.
  cholmod_dense* rhs = cholmod_zeros(static_cast<std::size_t>(n), 2, CHOLMOD_REAL, &cm);
  double* rx = static_cast<double*>(rhs->x);
  for (int k = 0; k < n; ++k) {
    rx[k] = -g_[k];
    rx[n + k] = b_[k];
  }
  cholmod_dense* sol = cholmod_solve(CHOLMOD_A, chol_->L, rhs, &cm);
  cholmod_free_dense(&rhs, &cm);
  if (!sol) return out;
  const Eigen::Map<const Eigen::VectorXd> u(static_cast<const double*>(sol->x), n);       // −A⁻¹ g_x
  const Eigen::Map<const Eigen::VectorXd> w(static_cast<const double*>(sol->x) + n, n);   // A⁻¹ b
  out.dx = u;
  const double schur = c_ - b_.dot(w);
  out.scale_curvature = schur;
  if (scale_free_) {
    if (schur > 1e-300) {
      out.ds = (-gs_ - b_.dot(u)) / schur;
      out.dx -= out.ds * w;
    }
  }
  cholmod_free_dense(&sol, &cm);
  out.ok = out.dx.allFinite() && std::isfinite(out.ds);
  seconds_factorise_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace resectar::reg
