// Gauss-Newton with backtracking line search over a ceres::Problem (DESIGN.md §4: Ceres has
// no Gauss-Newton with line search for least squares, so the loop is ours): residuals, gradient
// and the sparse Jacobian from ceres::Problem::Evaluate (robust losses applied), the normal
// equations JᵀJ δ = −Jᵀr solved by sparse Cholesky (CHOLMOD, supernodal), and the step
// halved until the cost decreases (Armijo). Parameter blocks are updated in place; constant
// blocks stay as they are.
#pragma once

#include <string>
#include <vector>

namespace ceres {
class Problem;
}

namespace resectar::reg {

struct GaussNewtonOptions {
  int max_iterations = 10;
  double function_tolerance = 1e-8;   // stop when the relative cost decrease is below this
  double armijo = 1e-4;               // sufficient decrease: cost ≤ cost₀ + armijo · α · gᵀδ
  int max_halvings = 20;
  double damping = 1e-9;              // added to JᵀJ's diagonal, relative to its largest entry
  bool Check() const;
};

struct GaussNewtonIteration {
  double cost = 0.0;        // Ceres' ½ Σ ρ(‖f‖²) after the step
  double step_length = 0.0; // α
};

struct GaussNewtonResult {
  bool converged = false;
  std::string message;
  double initial_cost = 0.0, final_cost = 0.0;
  std::vector<GaussNewtonIteration> iterations;
  double seconds_evaluate = 0.0, seconds_solve = 0.0;
};

GaussNewtonResult MinimiseGaussNewton(ceres::Problem* problem, const GaussNewtonOptions& options = {});

}  // namespace resectar::reg
