#include "fem/statics.h"

#include <Eigen/SparseCholesky>
#include <cmath>
#include <stdexcept>

namespace resectar::fem {

namespace {
Eigen::MatrixX3d AsPositions(const Eigen::VectorXd& x) {
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>(
      x.data(), x.size() / 3, 3);
}
Eigen::VectorXd AsVector(const Eigen::MatrixX3d& X) {
  Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> R = X;
  return Eigen::Map<const Eigen::VectorXd>(R.data(), R.size());
}
}  // namespace

StaticResult SolveStatic(const StvkModel& model, const Eigen::MatrixX3d& X_initial,
                         const std::vector<bool>& fixed, const Eigen::VectorXd& external_force,
                         const StaticOptions& options) {
  const int n = model.num_dofs();
  if (X_initial.rows() != model.num_nodes() || static_cast<int>(fixed.size()) != n ||
      external_force.size() != n || !options.Check()) {
    throw std::invalid_argument("static solve: sizes do not match the model");
  }
  std::vector<int> free_index(n, -1), free_dofs;
  for (int i = 0; i < n; ++i) {
    if (!fixed[i]) {
      free_index[i] = static_cast<int>(free_dofs.size());
      free_dofs.push_back(i);
    }
  }
  const int nf = static_cast<int>(free_dofs.size());
  Eigen::VectorXd x = AsVector(X_initial);
  auto potential = [&](const Eigen::VectorXd& v, Eigen::VectorXd* grad) {
    const double e = model.EnergyAndGradient(AsPositions(v), grad);
    if (grad) *grad -= external_force;
    return e - external_force.dot(v);
  };
  StaticResult r;
  const double scale = std::max(1.0, external_force.norm());
  Eigen::VectorXd g;
  double pi = potential(x, &g);
  Eigen::SparseMatrix<double> H;
  for (r.iterations = 0; r.iterations < options.max_iterations; ++r.iterations) {
    Eigen::VectorXd gf(nf);
    for (int k = 0; k < nf; ++k) gf[k] = g[free_dofs[k]];
    r.gradient_norm = gf.norm();
    if (r.gradient_norm <= options.gradient_tolerance * scale) {
      r.converged = true;
      break;
    }
    model.Hessian(AsPositions(x), &H);
    // Restrict to the free dofs.
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(static_cast<std::size_t>(H.nonZeros()));
    for (int c = 0; c < H.outerSize(); ++c) {
      if (free_index[c] < 0) continue;
      for (Eigen::SparseMatrix<double>::InnerIterator it(H, c); it; ++it) {
        if (free_index[it.row()] >= 0) trip.emplace_back(free_index[it.row()], free_index[c], it.value());
      }
    }
    Eigen::SparseMatrix<double> Hf(nf, nf);
    Hf.setFromTriplets(trip.begin(), trip.end());
    // Away from rest StVK's Hessian can be indefinite: shift it until the step descends.
    Eigen::VectorXd dx;
    double shift = 0.0;
    const double diag_scale = Hf.diagonal().cwiseAbs().maxCoeff() + 1e-30;
    for (int attempt = 0; attempt < 30; ++attempt) {
      Eigen::SparseMatrix<double> A = Hf;
      if (shift > 0) {
        for (int k = 0; k < nf; ++k) A.coeffRef(k, k) += shift;
      }
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(A);
      if (ldlt.info() == Eigen::Success && (ldlt.vectorD().array() > 0).all()) {
        dx = ldlt.solve(-gf);
        if (ldlt.info() == Eigen::Success && dx.allFinite() && gf.dot(dx) < 0) break;
      }
      dx.resize(0);
      shift = shift == 0.0 ? 1e-8 * diag_scale : shift * 10.0;
    }
    if (dx.size() == 0) break;  // no descent direction: report not converged
    // Backtracking (Armijo) on Π.
    double step = 1.0;
    Eigen::VectorXd x_new = x, g_new;
    double pi_new = pi;
    bool accepted = false;
    for (int ls = 0; ls < 40; ++ls) {
      x_new = x;
      for (int k = 0; k < nf; ++k) x_new[free_dofs[k]] += step * dx[k];
      pi_new = potential(x_new, &g_new);
      if (std::isfinite(pi_new) && pi_new <= pi + 1e-4 * step * gf.dot(dx)) {
        accepted = true;
        break;
      }
      step *= 0.5;
    }
    if (!accepted) {
      // At round-off level Π cannot decrease further; accept if the gradient still shrinks.
      Eigen::VectorXd gf_new(nf);
      for (int k = 0; k < nf; ++k) gf_new[k] = g_new[free_dofs[k]];
      if (gf_new.norm() < r.gradient_norm) {
        accepted = true;
      } else {
        break;
      }
    }
    x = x_new;
    g = g_new;
    pi = pi_new;
  }
  r.X = AsPositions(x);
  StvkStats stats;
  r.energy = model.Energy(r.X, &stats);
  r.num_inverted = stats.num_inverted;
  r.potential = pi;
  return r;
}

Eigen::VectorXd GravityLoads(const StvkModel& model, double density, const Eigen::Vector3d& g) {
  Eigen::VectorXd f = Eigen::VectorXd::Zero(model.num_dofs());
  for (int t = 0; t < model.num_tets(); ++t) {
    const Eigen::Vector3d w = density * model.rest_volumes()[t] * g / 4.0;
    for (int a = 0; a < 4; ++a) f.segment<3>(3 * model.tets()(t, a)) += w;
  }
  return f;
}

}  // namespace resectar::fem
