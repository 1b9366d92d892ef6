// Virtual correspondences of the contour term (core paper §2.3, DESIGN.md §4): the deformed
// surface is rendered in a keyframe with the CPU rasterizer; each contour-fragment pixel c_k is
// paired with the nearest pixel of the render's silhouette boundary and the surface point under
// that pixel (face id and barycentrics), so that E_contour pulls the silhouette onto the
// operator's contour.
#pragma once

#include <vector>

#include <Eigen/Geometry>

#include "core/geometry/rasterizer.h"
#include "core/geometry/tri_mesh.h"
#include "core/io/annotations.h"

namespace resectar::reg {

struct ContourMatch {
  Eigen::Vector2d contour = Eigen::Vector2d::Zero();   // c_k [px]
  Eigen::Vector2i silhouette = Eigen::Vector2i::Zero();  // the nearest boundary pixel
  int face = -1;                                       // the surface under it
  Eigen::Vector3d bary = Eigen::Vector3d::Zero();      // weights of the face's vertices 0, 1, 2
  double distance_px = 0.0;
};

// `mesh` seen through camera_from_mesh; fragments in the same (undistorted) image. Contour
// pixels farther than max_distance_px from the silhouette are left out (outliers, or a
// silhouette hidden in this render). Silhouette pixels on the image border (where the image
// cuts the surface off) are never matched.
std::vector<ContourMatch> MatchContours(const geometry::TriMesh& mesh, const Eigen::Isometry3d& camera_from_mesh,
                                        const geometry::PinholeCamera& camera,
                                        const std::vector<io::Polyline2d>& fragments, double max_distance_px = 40.0);

}  // namespace resectar::reg
