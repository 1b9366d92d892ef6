// St Venant-Kirchhoff mechanics on linear tetrahedra (core paper §2.1: E_internal is the StVK
// strain energy of the FEM). Plain Eigen API: rest nodes V (#V×3 [mm]), tets T (#T×4), one
// material per tet. Positions X are #V×3 [mm]; vectors over degrees of freedom are 3·#V long,
// ordered (x0, y0, z0, x1, ...).
//
//   F = Ds · Dm⁻¹,  E = ½(FᵀF − I),  W = μ tr(E²) + ½λ (tr E)²,  E_internal = Σ_t V_t W(F_t).
//
// Energy units: Young's modulus unit × mm³ (kPa·mm³ = µJ when E is in kPa). StVK is a polynomial
// in X, so inverted tets (det F ≤ 0) give finite values: they are counted, never NaN.
//
// The least-squares form writes each tet's energy as |r_t|² with r_t = √V_t · Lᵀ e(F), where
// e = (E11, E22, E33, E12, E13, E23) and W = eᵀ Q e, Q = L Lᵀ (Cholesky; Q is positive definite
// for μ > 0, λ > −2μ/3). That is 6 residuals per tet, ready for Gauss-Newton and Ceres.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

namespace resectar::fem {

// Lamé parameters from Young's modulus and Poisson's ratio (same unit as E).
inline double LameLambda(double young, double poisson) {
  return young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson));
}
inline double LameMu(double young, double poisson) { return young / (2.0 * (1.0 + poisson)); }

struct StvkStats {
  int num_inverted = 0;  // tets with det F <= 0
};

class StvkModel {
 public:
  static constexpr int kResidualsPerTet = 6;

  // young, poisson: one value per tet (#T), or a single value for all. Throws
  // std::invalid_argument for bad shapes, out-of-range indices, degenerate rest tets
  // (|volume| < 1e-12 mm³) or invalid materials (E <= 0, ν outside (−1, 0.5)). Rest tets of
  // negative orientation are accepted (their volume is taken as positive).
  StvkModel(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T, const Eigen::VectorXd& young,
            const Eigen::VectorXd& poisson);

  int num_nodes() const { return num_nodes_; }
  int num_tets() const { return static_cast<int>(T_.rows()); }
  int num_dofs() const { return 3 * num_nodes_; }
  const Eigen::MatrixX4i& tets() const { return T_; }
  const Eigen::VectorXd& rest_volumes() const { return volume_; }  // [mm³], positive
  // Threads for assembly; 0 = hardware concurrency. Small meshes run on one thread.
  void set_num_threads(int n) { num_threads_ = n; }

  double Energy(const Eigen::MatrixX3d& X, StvkStats* stats = nullptr) const;
  // Per-tet energies (#T).
  Eigen::VectorXd TetEnergies(const Eigen::MatrixX3d& X) const;
  // Energy and its gradient dE/dX (3·#V); the internal force is −gradient.
  double EnergyAndGradient(const Eigen::MatrixX3d& X, Eigen::VectorXd* gradient,
                           StvkStats* stats = nullptr) const;
  // Tangent stiffness d²E/dX² (3·#V square, symmetric; indefinite away from rest).
  void Hessian(const Eigen::MatrixX3d& X, Eigen::SparseMatrix<double>* hessian) const;
  // Residuals r (6·#T) with |r|² = Energy, and their Jacobian dr/dX (6·#T × 3·#V, row-major
  // storage, 12 entries per row). Either output may be null.
  void Residuals(const Eigen::MatrixX3d& X, Eigen::VectorXd* residuals,
                 Eigen::SparseMatrix<double, Eigen::RowMajor>* jacobian) const;
  // One tet's 6 residuals (|r|² = its energy) at the positions x of its 4 nodes (rows, in
  // tets() order), and dr/dx (column 3·m + i: node m, axis i). Either output may be null. For
  // solvers that assemble per element (Ceres residual blocks).
  void TetResiduals(int t, const Eigen::Matrix<double, 4, 3>& x, Eigen::Matrix<double, 6, 1>* r,
                    Eigen::Matrix<double, 6, 12>* jacobian) const;

 private:
  struct TetData {
    Eigen::Matrix3d Dm_inv;           // inverse rest edge matrix
    Eigen::Matrix<double, 4, 3> grad;  // shape-function gradients (rows) [1/mm]
    Eigen::Matrix<double, 6, 6> Lt;    // Lᵀ of the per-tet quadratic form, times √V
    double lambda, mu;
  };
  template <typename Fn>
  void ForEachTetChunk(const Fn& fn) const;

  int num_nodes_;
  Eigen::MatrixX4i T_;
  Eigen::VectorXd volume_;
  std::vector<TetData> data_;
  int num_threads_ = 0;
  // Hessian sparsity pattern and, per tet, the value index of each of its 144 entries.
  Eigen::SparseMatrix<double> hessian_pattern_;
  std::vector<int> hessian_slots_;
};

}  // namespace resectar::fem
