// Conforming tetrahedral meshes from Debian's `tetgen` executable. TetGen is AGPL-3, so it is
// run as a separate program and never linked (DESIGN.md §7): the surface goes out as a .smesh,
// the mesh comes back as .node/.ele.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/base/progress.h"
#include "core/geometry/tri_mesh.h"

namespace resectar::prep {

struct TetgenOptions {
  double radius_edge_ratio = 1.5;  // quality bound (-q); smaller = better shaped, more tets
  double max_volume_mm3 = 200.0;   // maximum tet volume (-a) [mm³] (≈ a 6 mm cell); 0 = no bound
  double timeout_s = 300.0;        // wall-clock limit of the tetgen run
  bool Check() const { return radius_edge_ratio >= 1.0 && max_volume_mm3 >= 0 && timeout_s > 0; }
};

struct TetgenMesh {
  Eigen::MatrixX3d V;  // #V×3 [mm]
  Eigen::MatrixX4i T;  // #T×4, positively oriented
  std::string log;     // what tetgen printed
};

// Meshes the inside of a closed surface. `name` is used in messages. Throws
// base::ExternalProgramError when tetgen is missing (naming the Debian package), fails or
// refuses the surface (self-intersecting facets are listed as tetgen reports them).
TetgenMesh RunTetgen(const geometry::TriMesh& surface, const std::string& name,
                     const TetgenOptions& options, const std::filesystem::path& work_dir,
                     const base::Progress& progress = base::Progress());

// Quadratic tetrahedra (10 nodes) in CalculiX's C3D10 node order: corners 1–4, then the
// midside nodes of edges (1-2), (2-3), (3-1), (1-4), (2-4), (3-4) (issue 11's simulated
// ground truth). TetGen's -o2 writes its midside nodes in another order, which is not assumed:
// each is matched to the edge it is the midpoint of, and a node that is no edge's midpoint is an
// error.
struct QuadraticTetMesh {
  Eigen::MatrixX3d V;                       // #V×3 [mm]: corners and midside nodes
  Eigen::Matrix<int, Eigen::Dynamic, 10> T;  // #T×10, positively oriented corners
  Eigen::VectorXi region;                   // per tet: 0 outside every inner shell, k inside shell k (1-based)
  std::string log;
};

// Meshes a closed `outer` surface with closed `inner` shells inside it (tumours) as conforming
// internal boundaries; each tet is labelled by the shell it lies in. `keep_boundary` (TetGen -Y)
// keeps the input surfaces' triangles (the quality bound then refines the inside only). Throws as
// RunTetgen, and base::InputError when an inner shell has no interior point inside the outer one.
QuadraticTetMesh RunTetgenQuadratic(const geometry::TriMesh& outer, const std::vector<geometry::TriMesh>& inner,
                                    const std::string& name, const TetgenOptions& options, bool keep_boundary,
                                    const std::filesystem::path& work_dir,
                                    const base::Progress& progress = base::Progress());

// The C3D10 midside slots as corner pairs (0-based): {0,1}, {1,2}, {2,0}, {0,3}, {1,3}, {2,3}.
extern const int kC3D10Edges[6][2];

}  // namespace resectar::prep
