// Densification of the posed keyframes (core paper §2.3 used a commercial dense SfM; Debian's
// COLMAP has no CPU multi-view stereo, DESIGN.md §7): for each keyframe a depth map from its
// best-conditioned partner (rectified with OpenCV, semi-global matching), each depth point kept
// only when another keyframe's depth map agrees with it, then fused on a voxel grid with normals
// and colours, isolated voxels removed. Stereo laparoscopes use the same depth-from-pair with
// the calibrated right camera instead of a partner keyframe, in millimetres.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/base/progress.h"
#include "core/io/point_cloud.h"

namespace resectar::recon {

struct DenseOptions {
  double image_scale = 0.75;       // matching resolution (of 1280×720: 960×540)
  int block_size = 5;              // SGBM block [px]
  double min_angle_deg = 4.0;      // triangulation angle of a keyframe pair at the scene
  double max_angle_deg = 25.0;
  double max_axis_angle_deg = 45.0;  // between the two optical axes
  double max_along = 0.25;         // |cos| of the angle between baseline and optical axis
  double edge_jump = 0.01;         // drop points whose 3×3 neighbours differ in depth by more
  double consistency = 0.005;       // depths agree within this fraction
  int min_agreeing_views = 1;      // other depth maps that must agree
  double voxel_px = 1.0;           // fusion voxel: this many matching pixels at the median depth
  int min_neighbours = 3;          // isolated voxels (fewer occupied neighbours of 26) removed
  bool Check() const;
};

// A posed, undistorted view with the pinhole camera matrix K (OpenCV convention).
struct PosedView {
  int frame = 0;
  cv::Mat image;                    // BGR
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();
};

// One depth map: points in the world frame, with normals and colours, and the depth image (in
// the view's camera at image_scale) for the consistency test.
struct DepthMap {
  int frame = 0;
  int partner = -1;                 // the partner keyframe (-1: the stereo right camera)
  std::vector<Eigen::Vector3d> points, normals;
  std::vector<Eigen::Matrix<std::uint8_t, 3, 1>> colors;
  cv::Mat depth;                    // CV_32F camera z, 0 where none
  Eigen::Matrix3d K_scaled = Eigen::Matrix3d::Identity();
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();
};

struct DenseResult {
  bool ok = false;
  std::string message;
  io::PointCloud cloud;             // world frame
  int depth_maps = 0;
  long long raw_points = 0, consistent_points = 0;
};

// Depth of view A from the pair (A, B), B_from_A = (R, t) in the units of the result, with the
// expected depth range [z_min, z_max]. Returns an empty map when the pair cannot be rectified.
DepthMap DepthFromPair(const cv::Mat& image_a, const Eigen::Matrix3d& K_a, const cv::Mat& image_b,
                       const Eigen::Matrix3d& K_b, const Eigen::Isometry3d& b_from_a, double z_min, double z_max,
                       const DenseOptions& options);

// The best partner for view `a` (camera_from_world) among `candidates` for depth at `depth`
// along its axis: a triangulation angle in range (near 8°), similar axes, a baseline across the
// view. −1 when none qualifies.
int ChoosePartner(const Eigen::Isometry3d& a, double depth, const std::vector<Eigen::Isometry3d>& candidates,
                  const DenseOptions& options);

// Mono: pairs of posed keyframes. `sparse` are the SfM points (world), which set each view's
// depth range and the voxel size.
DenseResult DensifyKeyframes(const std::vector<PosedView>& views, const std::vector<Eigen::Vector3d>& sparse,
                             const DenseOptions& options, const base::Progress& progress = base::Progress());

// Fuses depth maps (already in one world frame): consistency across maps, voxel grid, outliers.
DenseResult FuseDepthMaps(std::vector<DepthMap> maps, double voxel, const DenseOptions& options,
                          const base::Progress& progress = base::Progress());

}  // namespace resectar::recon
