// A deterministic CPU rasterizer for triangle meshes through a pinhole camera (DESIGN.md §1,
// core/geometry): per-pixel depth, face id and perspective-correct barycentric coordinates,
// silhouette masks and their boundary pixels. Registration samples it for silhouettes and
// depth (DESIGN.md §4: s from rendered depth, contour correspondences from the silhouette), so
// it is exact at pixel centres: pixel (x, y) is sampled at the point (x, y) of the OpenCV
// convention (centre of the top-left pixel = (0, 0)). Shared edges follow a top-left fill rule,
// so a pixel centre on an edge belongs to exactly one of the two triangles.
//
// Written here rather than with OpenGL/VTK rendering: it must run headless and deterministic in
// core/ (no rendering modules below ui/), and registration needs face ids and barycentrics per
// pixel, which an offscreen GL context gives only through extra passes and read-backs.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/geometry/tri_mesh.h"

namespace resectar::geometry {

// An undistorted pinhole camera; x right, y down, z forward (OpenCV).
struct PinholeCamera {
  int width = 0, height = 0;  // [px]
  double fx = 1, fy = 1, cx = 0, cy = 0;  // [px]
  Eigen::Vector2d Project(const Eigen::Vector3d& p_camera) const {
    return {fx * p_camera.x() / p_camera.z() + cx, fy * p_camera.y() / p_camera.z() + cy};
  }
  // From a camera matrix K (fx, fy, cx, cy; skew ignored) and the image size.
  static PinholeCamera FromK(const Eigen::Matrix3d& K, int width, int height) {
    PinholeCamera c;
    c.width = width;
    c.height = height;
    c.fx = K(0, 0);
    c.fy = K(1, 1);
    c.cx = K(0, 2);
    c.cy = K(1, 2);
    return c;
  }
};

// camera_from_world of a camera at `eye` looking at `target` (OpenCV axes), its x axis
// horizontal with respect to `up` and then turned by `roll` [rad] about the viewing axis.
Eigen::Isometry3d CameraLookingAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                                  double roll = 0.0,
                                  const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

struct RenderBuffers {
  int width = 0, height = 0;
  std::vector<float> depth;         // camera z [mm] of the nearest surface; +inf where empty
  std::vector<std::int32_t> face;   // triangle index, −1 where empty
  std::vector<float> bary;          // 2 per pixel: weights of the triangle's vertices 1 and 2
                                    // (vertex 0 gets 1 − b1 − b2), perspective-correct; only
                                    // meaningful where face >= 0
  int skipped_near = 0;             // triangles not drawn because they cross the near plane

  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * width + x; }
  bool covered(int x, int y) const { return face[index(x, y)] >= 0; }
};

struct RasterOptions {
  double near_mm = 1.0;  // triangles with a vertex closer than this are skipped (counted)
  // Skip triangles facing away from the camera: valid for closed, outward-oriented surfaces
  // seen from outside (organ models after RepairSurface), about twice as fast.
  bool cull_back_faces = false;
  bool Check() const { return near_mm > 0; }
};

// Renders `mesh` seen from camera_from_model (rigid, [mm]). Both sides of every triangle are
// drawn unless options.cull_back_faces. Reuses `out`'s memory.
void Rasterize(const TriMesh& mesh, const Eigen::Isometry3d& camera_from_model,
               const PinholeCamera& camera, RenderBuffers* out, const RasterOptions& options = {});

// Where the ray from `eye` through `target` first meets `mesh`: a one-pixel render along it (the
// visibility test the rasteriser gives; an AABB tree per query is not worth building for a few
// rays). False when it misses.
bool FirstHit(const TriMesh& mesh, const Eigen::Vector3d& eye, const Eigen::Vector3d& target, Eigen::Vector3d* hit);

// The covered pixels that have an uncovered 4-neighbour (or lie on the image border), as (x, y).
std::vector<Eigen::Vector2i> SilhouetteBoundary(const RenderBuffers& buffers);

// The model-frame surface point under a covered pixel (from face id and barycentrics).
Eigen::Vector3d SurfacePoint(const TriMesh& mesh, const RenderBuffers& buffers, int x, int y);

}  // namespace resectar::geometry
