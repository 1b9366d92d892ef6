// Cropping the dense cloud with the operator's lasso(s) (core paper §2.3: "the operator crops
// non-organ points roughly"; DESIGN.md §3 annotations/crop.json): a point is kept when at least
// one lasso keyframe sees it and it projects inside the lasso of every lasso keyframe whose
// image it falls in, so several lassos carve the organ like silhouettes. Points behind a camera
// do not fall in its image.
#pragma once

#include <vector>

#include <Eigen/Geometry>

#include "core/io/annotations.h"
#include "core/io/point_cloud.h"

namespace resectar::recon {

struct CropView {
  int frame = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // undistorted keyframe camera
  int width = 0, height = 0;
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();
};

// Throws base::InputError when a lasso names a keyframe that `views` lacks. `kept`, when given,
// gets one flag per input point (1: kept), e.g. for the points off the organ.
io::PointCloud CropCloud(const io::PointCloud& cloud, const io::CropAnnotations& crop,
                         const std::vector<CropView>& views, std::vector<char>* kept = nullptr);

// Point in a closed polygon (even-odd rule).
bool InsidePolygon(const io::Polyline2d& polygon, const Eigen::Vector2d& p);

}  // namespace resectar::recon
