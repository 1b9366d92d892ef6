// The Gauss-Newton normal equations of the deformable registration (core paper §2.3
// "Optimisation") assembled directly, on a sparsity pattern fixed for the whole solve, with the
// scale s as a bordering unknown:
//
//   [ A   b ] [δx]     [g_x]
//   [ bᵀ  c ] [δs] = − [g_s]      A: 3·#nodes square, block-sparse (3×3 per node pair).
//
// The pattern of A is the union of node cliques that can couple — every tetrahedron, and every
// surface face's embedding nodes (a cloud point or contour pixel on that face touches only
// those) — so it does not change when the correspondences do. CHOLMOD analyses it once (METIS
// ordering) and each iteration only refactorises numerically; s is eliminated by its Schur
// complement (two solves with the same factor), which keeps A's ordering free of a dense row
// and gives the curvature of the energy along s with x re-optimised — the scale confidence.
//
// Written here because the generic path (a ceres::Problem rebuilt per iteration, its Jacobian
// evaluated into CRS, JᵀJ formed and analysed every time) spent most of the registration's
// time on bookkeeping: Ceres has no fixed-pattern normal-equation assembly for changing residual
// sets, and Eigen's sparse Cholesky is several times slower than CHOLMOD's supernodal one here.
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Core>

namespace resectar::reg {

class NodeNormalEquations {
 public:
  // num_nodes nodes of 3 unknowns each; `cliques` the node sets whose pairs may couple.
  NodeNormalEquations(int num_nodes, const std::vector<std::vector<int>>& cliques);
  ~NodeNormalEquations();
  NodeNormalEquations(const NodeNormalEquations&) = delete;
  NodeNormalEquations& operator=(const NodeNormalEquations&) = delete;

  int num_nodes() const { return num_nodes_; }
  void SetZero();
  // A's block (a, b) += B (and (b, a) += Bᵀ). Throws std::out_of_range when the pair is not in
  // the pattern.
  void AddBlock(int a, int b, const Eigen::Matrix3d& B);
  // b_a += v (A's coupling with s), c += v.
  Eigen::Ref<Eigen::VectorXd> coupling() { return b_; }
  double& scale_diagonal() { return c_; }
  Eigen::Ref<Eigen::VectorXd> gradient() { return g_; }  // g_x
  double& scale_gradient() { return gs_; }
  // Whether s is an unknown (false: δs = 0; the curvature along s is still computed).
  void set_scale_free(bool free) { scale_free_ = free; }

  struct Solution {
    bool ok = false;
    Eigen::VectorXd dx;  // 3·#nodes
    double ds = 0.0;
    // c − bᵀ A⁻¹ b: the GN curvature of the energy along s with x re-optimised (also when s
    // is held).
    double scale_curvature = 0.0;
    double damping = 0.0;  // β actually added to A's diagonal
    int cg_iterations = 0;  // 0: solved by a new factorisation
  };
  // Solves with β = damping · max diag(A) added to A's diagonal (raised tenfold until A
  // factorises, at most 6 times). refactor = false: preconditioned conjugate gradients with the
  // last factor (of an earlier A on the same pattern) as the preconditioner, to a relative
  // residual of pcg_tolerance in at most pcg_max_iterations, else a new factorisation.
  Solution Solve(double damping = 1e-9, bool refactor = true);
  void set_pcg(double tolerance, int max_iterations) {
    pcg_tolerance_ = tolerance;
    pcg_max_iterations_ = max_iterations;
  }
  double seconds_factorise() const { return seconds_factorise_; }

 private:
  int Position(int a, int b) const;  // index of block row a (a ≤ b) in block column b, −1 when absent
  void Multiply(const Eigen::VectorXd& x, double beta, Eigen::VectorXd* y) const;
  bool Pcg(const Eigen::VectorXd& rhs, double beta, double tolerance, int max_iterations, Eigen::VectorXd* u, int* iterations);

  int num_nodes_;
  std::vector<std::vector<int>> rows_;  // per block column b: the block rows a ≤ b, ascending
  std::vector<int> p_, i_;              // CSC of A's upper part (diagonal blocks stored whole)
  std::vector<double> x_;
  Eigen::VectorXd b_, g_;
  double c_ = 0.0, gs_ = 0.0;
  bool scale_free_ = true;
  double seconds_factorise_ = 0.0;
  bool factored_ = false;
  double pcg_tolerance_ = 1e-3;
  int pcg_max_iterations_ = 25;
  struct Cholmod;
  std::unique_ptr<Cholmod> chol_;
};

}  // namespace resectar::reg
