// Initialisation of the registration (core paper §2.3 "Initialisation", DESIGN.md §4): PnP from
// the operator's ≥ 4 model ↔ keyframe correspondences (SQPnP, then Levenberg-Marquardt
// refinement; OpenCV's iterative solver alone needs ≥ 6 points) gives M_a = camera1_from_model
// [mm]; the scale s of the SfM world is the median ratio of the model's rendered depth to the
// cloud's depth over cloud points inside the rendered silhouette in that keyframe; and
// M = M_s · M_1⁻¹ · M_s⁻¹ · M_a = scaledworld_from_model, which is rigid.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/geometry/tri_mesh.h"
#include "core/io/annotations.h"
#include "core/io/point_cloud.h"

namespace resectar::reg {

struct InitOptions {
  double max_reprojection_px = 25.0;  // PnP fits worse than this (RMS): refuse [px]
  int min_scale_points = 30;          // cloud points inside the silhouette needed for s
  bool Check() const;
};

struct InitResult {
  bool ok = false;
  std::string message;
  Eigen::Isometry3d camera_from_model = Eigen::Isometry3d::Identity();  // M_a [mm]
  double reprojection_rms_px = 0.0, reprojection_max_px = 0.0;
  double scale = 0.0;               // s: mm per SfM unit
  int scale_points = 0;             // cloud points the median was taken over
  Eigen::Isometry3d scaledworld_from_model = Eigen::Isometry3d::Identity();  // M
};

// PnP only (M_a and its reprojection errors). Throws base::InputError for fewer than 4 pairs.
InitResult SolveInitialPose(const io::InitAnnotations& pairs, const Eigen::Matrix3d& K, const InitOptions& options = {});

// The whole initialisation. `organ` in the pre-operative frame [mm]; `cloud` in the SfM world
// (with normals, as the dense cloud has them, points facing away from the keyframe are left
// out of the scale; without, the organ's far side biases s low);
// camera1_from_world = M_1 of the keyframe the pairs are in [SfM units]; image size for the
// render. A result with ok == false says why (PnP fit too poor, the model renders outside the
// image, too few cloud points inside its silhouette).
InitResult Initialise(const io::InitAnnotations& pairs, const geometry::TriMesh& organ, const io::PointCloud& cloud,
                      const Eigen::Isometry3d& camera1_from_world, const Eigen::Matrix3d& K, int width, int height,
                      const InitOptions& options = {});

// M = M_s · M_1⁻¹ · M_s⁻¹ · M_a for a given s (a stereo reconstruction knows it).
Eigen::Isometry3d ScaledWorldFromModel(const Eigen::Isometry3d& camera1_from_model,
                                       const Eigen::Isometry3d& camera1_from_world, double scale);

}  // namespace resectar::reg
