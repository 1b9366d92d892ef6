// The phantoms' independent mechanics (issue 11): a static, geometrically nonlinear solve of a
// nearly incompressible neo-Hookean body by CalculiX (`ccx`, Debian package calculix-ccx), run
// as a program through base::RunProcess. Nothing of fem/ is used: another constitutive law
// (CalculiX's NEO HOOKE, W = C10 (Ī₁ − 3) + (J − 1)²/D1), another element (quadratic C3D10
// tetrahedra), another mesh and another solver (SPOOLES), so the registration is not measured
// against its own model (no inverse crime).
//
// Units are mm, N, s and tonnes: stresses in MPa (1 kPa = 1e-3 MPa), densities in t/mm³
// (1000 kg/m³ = 1e-9 t/mm³), gravity in mm/s². The input deck, CalculiX's output and the
// parsed displacements stay in the work folder (ground_truth/fem/ for a phantom).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/base/progress.h"
#include "core/prep/tetgen.h"

namespace resectar::phantom {

// A neo-Hookean material from Young's modulus and Poisson's ratio (small-strain equivalents):
// C10 = μ/2 = E / (4 (1 + ν)), D1 = 2/K = 6 (1 − 2ν) / E.
struct NeoHookean {
  std::string name;            // the element set's name in the deck (E_<name>)
  double young_kpa = 10.0;
  double poisson = 0.45;
  double density_kg_m3 = 1050.0;
  double C10_mpa() const;
  double D1_per_mpa() const;
};

struct CcxLoadCase {
  std::vector<NeoHookean> materials;  // one per mesh region (region r uses materials[r])
  std::vector<int> fixed_nodes;       // all three displacements zero (0-based node indices)
  // Prescribed displacements, ramped with the step: (node, dof 0..2, value [mm]).
  struct Prescribed {
    int node;
    int dof;
    double value_mm;
  };
  std::vector<Prescribed> prescribed;
  Eigen::Vector3d gravity_mm_s2 = Eigen::Vector3d::Zero();  // zero: no gravity
  // *STATIC time stepping: initial increment, and the smallest one before CalculiX gives up.
  double initial_increment = 0.25;
  double min_increment = 1e-5;
  int max_increments = 100;
  // Nodes whose reaction forces are summed (the uniaxial test's loaded face).
  std::vector<int> reaction_nodes;
};

struct CcxOptions {
  int threads = 1;           // OMP_NUM_THREADS / CCX_NPROC_EQUATION_SOLVER (results are identical for 1 and 2)
  double timeout_s = 600.0;  // the solve's wall-clock limit
  bool Check() const { return threads >= 1 && threads <= 64 && timeout_s > 0; }
};

struct CcxResult {
  Eigen::MatrixX3d displacement_mm;  // per mesh node, at the end of the step
  Eigen::Vector3d reaction_n = Eigen::Vector3d::Zero();  // the sum over reaction_nodes [N]
  double relative_residual = 0.0;  // largest residual force / average force, last iteration
  int increments = 0;              // converged increments
  int iterations = 0;              // Newton iterations over all increments
  double elapsed_s = 0.0;
  std::filesystem::path deck;      // the .inp written
  std::string version;             // "2.20"
};

// Writes the deck (job.inp) into `work_dir` and runs ccx on it. Throws base::ExternalProgramError
// when ccx is missing (naming the Debian package), times out, reports an error or does not
// converge (its last lines quoted), base::FormatError when its .dat output cannot be read.
CcxResult RunCalculix(const prep::QuadraticTetMesh& mesh, const CcxLoadCase& load, const CcxOptions& options,
                      const std::filesystem::path& work_dir, const base::Progress& progress = base::Progress());

// The deck alone (for tests and ground_truth/fem/job.inp).
std::string CalculixDeck(const prep::QuadraticTetMesh& mesh, const CcxLoadCase& load);

// |J − 1| of every element at its centroid under a displacement field (the quadratic
// tetrahedron's shape functions): the truth's volume change check.
Eigen::VectorXd VolumeChange(const prep::QuadraticTetMesh& mesh, const Eigen::MatrixX3d& displacement_mm);

}  // namespace resectar::phantom
