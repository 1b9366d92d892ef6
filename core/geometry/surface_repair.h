// Validation and repair of segmented surfaces with CGAL's Polygon Mesh Processing (issue 3 of
// model preparation): duplicate vertices merged, degenerate and duplicate triangles removed,
// orientation made consistent and outward, small disconnected pieces removed, small holes
// filled, non-manifold vertices and edges split by going through a polygon soup (CGAL's
// repair_polygon_soup and orient_polygon_soup), after which the small sheets that made them go
// as small pieces. What cannot be repaired safely — self-intersections, large holes, two large
// pieces — is a clear error naming the surface, the problem and where.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/geometry/tri_mesh.h"

namespace resectar::geometry {

struct RepairOptions {
  double min_piece_fraction = 0.02;  // pieces with fewer faces than this × the largest go
  int max_hole_edges = 24;           // holes bounded by up to this many edges are filled
  bool Check() const {
    return min_piece_fraction >= 0 && min_piece_fraction < 1 && max_hole_edges >= 0;
  }
};

struct RepairReport {
  int merged_vertices = 0;       // duplicate points merged
  int removed_triangles = 0;     // degenerate or duplicate triangles dropped
  int removed_pieces = 0;        // small disconnected pieces dropped
  int removed_piece_triangles = 0;
  int filled_holes = 0;
  int duplicated_vertices = 0;   // points CGAL duplicated where sheets met non-manifoldly
  bool reoriented = false;       // faces reversed to point outwards
  bool orientation_fixed = false;  // inconsistent triangle orders made consistent
  std::vector<std::string> Actions() const;  // human lines, empty when nothing was done
};

// Returns a closed, manifold, outward-oriented surface without self-intersections, or throws
// base::InputError("<name>: <problem>").
TriMesh RepairSurface(const TriMesh& mesh, const std::string& name, const RepairOptions& options,
                      RepairReport* report);

// Point-in-solid and distance queries on a closed surface (CGAL AABB tree).
class SurfaceQuery {
 public:
  explicit SurfaceQuery(const TriMesh& closed_surface);
  ~SurfaceQuery();
  SurfaceQuery(const SurfaceQuery&) = delete;
  SurfaceQuery& operator=(const SurfaceQuery&) = delete;

  bool Inside(const Eigen::Vector3d& p) const;           // on the surface counts as inside
  double Distance(const Eigen::Vector3d& p) const;       // to the surface [mm]
  double SignedDistance(const Eigen::Vector3d& p) const;  // negative inside [mm]
  // Sorted x coordinates where the line {(x, y, z) : x ∈ ℝ} crosses the surface (for inside
  // tests of whole grid rows by parity). The line is nudged by ~1e-7 of the surface's size so
  // that it does not run exactly through vertices or edges.
  std::vector<double> CrossingsAlongX(double y, double z) const;
  // True when the axis-aligned box [lo, hi] meets the surface itself.
  bool BoxTouchesSurface(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) const;

  // The closest surface point to p: its position, the input mesh's face index and the
  // barycentric weights of that face's vertices 0, 1, 2 (they sum to 1; the registration's
  // point term writes the point as their combination).
  struct ClosestHit {
    Eigen::Vector3d point = Eigen::Vector3d::Zero();
    int face = -1;
    Eigen::Vector3d bary = Eigen::Vector3d::Zero();
  };
  ClosestHit Closest(const Eigen::Vector3d& p) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace resectar::geometry
