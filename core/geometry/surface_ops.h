// Surfaces from label volumes and safe-margin offsets (core paper §2.1; DESIGN.md §4 "each
// tumour's safe margin is the tumour dilated by w mm"), with VTK's imaging filters.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

#include "core/geometry/tri_mesh.h"

namespace resectar::geometry {

struct LabelSurfaceOptions {
  int smoothing_iterations = 20;   // windowed-sinc (non-shrinking) iterations; 0 = none
  double smoothing_passband = 0.1;  // lower = smoother
  int target_triangles = 20000;    // decimate to about this many; 0 = keep all
  bool Check() const {
    return smoothing_iterations >= 0 && smoothing_passband > 0 && smoothing_passband <= 2 &&
           target_triangles >= 0;
  }
};

// The boundary of {voxels with one of `labels`} of a volume of `size` voxels (labels i fastest),
// in index coordinates, then mapped to world by world_from_index. Orientation is not fixed
// here (a reflecting direction matrix flips it); RepairSurface makes it outward.
TriMesh SurfaceFromLabels(const std::vector<std::int32_t>& voxels, const Eigen::Vector3i& size,
                          const std::vector<std::int32_t>& labels,
                          const std::function<Eigen::Vector3d(const Eigen::Vector3d&)>& world_from_index,
                          const LabelSurfaceOptions& options);

// Quadric decimation to about target_triangles (volume preserving); returns the input when it
// already has fewer. The result may need RepairSurface before use as a closed solid.
TriMesh DecimateSurface(const TriMesh& mesh, int target_triangles);

// The outward offset of a closed surface by w [mm]: the level set {signed distance = w},
// extracted from a signed-distance grid of spacing `voxel` [mm] (0: w/8, bounded so that the
// grid has at most ~2.5M samples). Exact for convex and concave shapes alike (a vertex-normal
// push is not: it fails at edges and corners).
TriMesh OffsetSurface(const TriMesh& closed_surface, double w, double voxel = 0.0);

}  // namespace resectar::geometry
