// The model package (model/, written by `prepare`) as the registration sees it: the StVK FEM
// (rest nodes, tets, per-tet materials) and the organ and tumour surfaces embedded in it, so
// that every surface point is a fixed linear combination of FEM nodes, p(x) = Σ c_k x_k
// (DESIGN.md §4: the transform function f(p; x) is linear in x).
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Sparse>

#include "core/geometry/tri_mesh.h"
#include "core/reg/terms.h"
#include "fem/stvk.h"

namespace resectar::reg {

struct EmbeddedSurface {
  geometry::TriMesh rest;                           // [mm, pre-operative frame]
  Eigen::SparseMatrix<double, Eigen::RowMajor> W;   // #V × #nodes, rows sum to 1
  // The surface at node positions X (#nodes × 3).
  Eigen::MatrixX3d Deformed(const Eigen::MatrixX3d& X) const { return W * X; }
  // The surface point of `face` at barycentrics `bary` (vertices 0, 1, 2) as nodes and weights.
  NodeCombination Combination(int face, const Eigen::Vector3d& bary) const;
};

struct RegistrationModel {
  std::string organ_type;       // model.json's (the registration preset's default)
  Eigen::MatrixX3d rest_nodes;  // #nodes × 3 [mm]
  Eigen::MatrixX4i tets;
  std::unique_ptr<fem::StvkModel> stvk;  // materials from fem.vtu's cell data
  Eigen::VectorXd young, poisson;         // those materials per tet [kPa], [-]
  EmbeddedSurface organ;
  std::vector<EmbeddedSurface> tumours, margins;
};

// Reads CASE/model/ (model.json, fem.vtu, organ.vtp, tumour_NN.vtp, margin_NN.vtp). Throws
// base::InputError when there is no model ("run prepare first"), base::FormatError naming the
// file when a part is inconsistent (embedding arrays missing, node ids out of range, weights
// that do not sum to 1).
RegistrationModel LoadRegistrationModel(const std::filesystem::path& case_dir);

}  // namespace resectar::reg
