// A phantom's intra-operative state simulated by CalculiX (issue 11): the pre-operative organ
// with its tumours as their own element sets, meshed with quadratic tetrahedra of about
// `element_size_mm`, nearly incompressible neo-Hookean (parameters drawn per seed from stated
// ranges), under gravity, supported by the tray (first version: every node within
// `base_clamp_mm` of the lowest point clamped — a frictionless contact would let the soft organ
// tip, and pins alone left it leaning by ~1.4 mm in the probe), and pushed by one or two tools
// at random places on the upper surface (a rounded 5–10 mm tip pressed 3–8 mm into the organ). The
// displacement is interpolated at the input surfaces' own vertices with the quadratic shape
// functions, so every truth point keeps its pre-operative correspondence.
//
// The canonical frame: z up, the tray below the organ (the phantom places it in the scene after).
#pragma once

#include <filesystem>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/base/progress.h"
#include "core/geometry/tri_mesh.h"
#include "core/phantom/calculix.h"

namespace resectar::phantom {

struct FemTruthOptions {
  double element_size_mm = 5.0;
  double young_min_kpa = 5.0, young_max_kpa = 15.0;  // the organ (kidney)
  double poisson_min = 0.45, poisson_max = 0.48;
  double tumour_stiffness_min = 5.0, tumour_stiffness_max = 20.0;  // × the organ's E
  double density_kg_m3 = 1050.0;
  bool gravity = true;
  double base_clamp_mm = 6.0;
  int tools = 1;                                      // 0 .. 2
  double push_min_mm = 3.0, push_max_mm = 8.0;
  double patch_min_mm = 5.0, patch_max_mm = 10.0;     // the tool tip's diameter (a hemisphere)
  CcxOptions solver;
  bool Check() const;
};

struct FemTruth {
  Eigen::MatrixX3d organ_displacement_mm;                 // per input organ vertex
  std::vector<Eigen::MatrixX3d> tumour_displacements_mm;  // per input tumour vertex
  prep::QuadraticTetMesh mesh;
  CcxResult solve;
  Eigen::VectorXd volume_change;    // |J − 1| per element
  nlohmann::json drawn;             // the drawn materials and tools, for phantom.json / truth.json
  nlohmann::json checks;            // truth_* metrics (see issue 11)
  double seconds_mesh = 0.0, seconds_solve = 0.0;
};

// Throws base::ExternalProgramError when tetgen or ccx fail (after retrying the solve with
// smaller increments), base::InputError for surfaces tetgen cannot mesh.
FemTruth SimulateFemTruth(const geometry::TriMesh& organ, const Eigen::MatrixX3d& organ_normals,
                          const std::vector<geometry::TriMesh>& tumours, const FemTruthOptions& options,
                          std::mt19937& rng, const std::filesystem::path& work_dir,
                          const base::Progress& progress = base::Progress());

// Displacements rounded to 0.1 µm (what the phantom's cached solution stores exactly).
Eigen::MatrixX3d RoundDisplacement(Eigen::MatrixX3d u);

// The quadratic shape functions of a C3D10 element at barycentric coordinates L (corners 1–4).
Eigen::Matrix<double, 10, 1> QuadraticTetShape(const Eigen::Vector4d& L);

// The displacement at points from the nodal field of a quadratic tet mesh: each point located
// in its element (or, just outside the mesh, the nearest element's field extended).
Eigen::MatrixX3d InterpolateDisplacement(const prep::QuadraticTetMesh& mesh, const Eigen::MatrixX3d& nodal,
                                         const Eigen::MatrixX3d& points);

}  // namespace resectar::phantom
