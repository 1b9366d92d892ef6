// Conforming tetrahedral meshes from Debian's `tetgen` executable. TetGen is AGPL-3, so it is
// run as a separate program and never linked (DESIGN.md §7): the surface goes out as a .smesh,
// the mesh comes back as .node/.ele.
#pragma once

#include <filesystem>
#include <string>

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

}  // namespace resectar::prep
