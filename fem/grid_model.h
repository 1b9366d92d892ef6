// The core paper's default deformation model (§2.1): a regular vertex grid (spacing h, 6 mm by
// default) cropped to the cells that touch the organ (or an exophytic tumour), each cell split
// into 6 tetrahedra around its main diagonal (the Kuhn/Freudenthal split, which is conforming:
// neighbouring cells split their shared face along the same diagonal). Points are embedded by
// trilinear interpolation in their cell, so f(p; x) = Σ w_c(p) x_c is linear in the nodes x.
#pragma once

#include <functional>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

namespace resectar::fem {

struct GridModel {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  // position of grid node (0,0,0) [mm]
  double spacing = 6.0;                               // h [mm]
  Eigen::Vector3i num_cells = Eigen::Vector3i::Zero();  // cells of the full box along x, y, z
  Eigen::MatrixX3d V;            // #V×3 kept node positions [mm]
  Eigen::MatrixX4i T;            // #T×4 tets, positively oriented, 6 per kept cell
  Eigen::MatrixX3i cell_coords;  // #C×3 integer coordinates of the kept cells
  Eigen::Matrix<int, Eigen::Dynamic, 8> cell_nodes;  // #C×8, corner c = (c&1, c>>1&1, c>>2&1)
  std::vector<int> cell_lookup;  // box cell (x + nx·(y + ny·z)) -> kept cell index, or -1

  int num_kept_cells() const { return static_cast<int>(cell_coords.rows()); }
  // Kept cell index of integer cell coordinates, or -1 (outside the box or not kept).
  int KeptCell(const Eigen::Vector3i& c) const;
};

// Builds the grid over the box [bbox_min, bbox_max] grown by half a cell on every side and keeps
// the cells for which keep(cell_min, cell_max) is true (cell bounds [mm]). Throws
// std::invalid_argument for a non-positive spacing, an empty box, more than 2^26 box cells or
// when no cell is kept.
GridModel BuildGridModel(const Eigen::Vector3d& bbox_min, const Eigen::Vector3d& bbox_max,
                         double spacing,
                         const std::function<bool(const Eigen::Vector3d& cell_min,
                                                  const Eigen::Vector3d& cell_max)>& keep);

// Points expressed as fixed linear combinations of FEM nodes: positions = W · X.
struct Embedding {
  Eigen::SparseMatrix<double, Eigen::RowMajor> W;  // #P × #V, each row sums to 1
  std::vector<int> extrapolated;  // points outside every element, embedded in the nearest one
};

// Trilinear embedding in the grid's kept cells. Points in no kept cell use the nearest kept
// cell with extrapolated weights and are listed in `extrapolated`.
Embedding EmbedTrilinear(const GridModel& grid, const Eigen::MatrixX3d& points);

// Barycentric embedding in a conforming tet mesh (V, T). Points in no tet use the tet whose
// smallest barycentric coordinate is largest, extrapolated, and are listed.
Embedding EmbedBarycentric(const Eigen::MatrixX3d& V, const Eigen::MatrixX4i& T,
                           const Eigen::MatrixX3d& points);

}  // namespace resectar::fem
