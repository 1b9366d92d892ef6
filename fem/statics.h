// Static equilibrium of a StVK body: minimise Π(X) = E_internal(X) − fᵀX over the free degrees
// of freedom, by Newton's method with a backtracking line search on Π. Fixed dofs keep their
// initial value (rollers fix single components). Used by the mechanics tests and to make
// physically meaningful reference states.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "fem/stvk.h"

namespace resectar::fem {

struct StaticOptions {
  int max_iterations = 100;        // Newton iterations
  double gradient_tolerance = 1e-10;  // stop when |∇Π_free| <= tol · max(1, |f|)
  bool Check() const { return max_iterations > 0 && gradient_tolerance > 0; }
};

struct StaticResult {
  bool converged = false;
  int iterations = 0;
  double energy = 0.0;          // internal energy at the solution
  double potential = 0.0;       // Π = E − fᵀX
  double gradient_norm = 0.0;   // |∇Π| over free dofs
  int num_inverted = 0;
  Eigen::MatrixX3d X;           // equilibrium positions [mm]
};

// fixed: 3·#V flags (true = that coordinate is held); external_force: 3·#V nodal dead loads
// (force units = Young's modulus unit × mm²). Throws std::invalid_argument on size mismatches.
StaticResult SolveStatic(const StvkModel& model, const Eigen::MatrixX3d& X_initial,
                         const std::vector<bool>& fixed, const Eigen::VectorXd& external_force,
                         const StaticOptions& options = {});

// Lumped gravity loads: each tet's weight (density × volume × g) shared equally by its 4 nodes.
// density in mass per mm³, g in mm/s² (a vector), result per dof.
Eigen::VectorXd GravityLoads(const StvkModel& model, double density, const Eigen::Vector3d& g);

}  // namespace resectar::fem
