// The organ's support (issue 17, step 1): in the ex-vivo protocol the organ lies on a ground
// surface, in vivo against the abdominal wall or the retroperitoneum. The SfM points off the
// organ — discarded by the lasso — are fitted with a plane by RANSAC; the registration then
// holds the organ's lowest surface on it (register.cc: a contact term, two-sided on the
// surface within a thin band of the lowest point, one-sided against penetration), which makes
// the scale observable: the camera sees the top, the plane fixes the bottom, and the model's
// thickness in mm between them is known.
//
// Why a hand-written RANSAC: OpenCV has no 3-D plane RANSAC, and CGAL's Efficient_RANSAC
// detects many shapes from oriented normals, where this needs the one plane under the organ
// with conditions on the organ's side of it (a few dozen lines, deterministic by seed).
#pragma once

#include <string>

#include <Eigen/Core>
#include <nlohmann/json_fwd.hpp>

#include "core/geometry/tri_mesh.h"
#include "core/io/point_cloud.h"

namespace resectar::reg {

struct SupportPlane {
  bool found = false;
  std::string message;  // why there is none, or a summary
  // In SfM units: n·q = offset on the plane, the organ on the side n·q > offset.
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  double offset = 0.0;
  int candidates = 0;   // cloud points off the organ considered
  int inliers = 0;
  double rms_mm = 0.0;              // inliers' distance to the plane, at the initial scale
  double organ_gap_mm = 0.0;        // the initially posed organ's lowest point above the plane
  nlohmann::json ToJson() const;
};

struct SupportOptions {
  double exclusion_mm = 5.0;    // cloud points nearer the initially posed organ are not candidates
  double threshold_mm = 1.0;    // RANSAC inlier distance
  int iterations = 400;
  int max_candidates = 6000;    // an even subsample of the off-organ points
  int min_inliers = 300;
  double min_inlier_fraction = 0.2;
  // The posed organ's lowest point at most this far from the plane. The registration checks it
  // again at the start it chooses (register.cc), where the pose is better than the
  // initialisation's (on a uterus phantom PnP put the organ 19 mm into the tray).
  double max_gap_mm = 40.0;
  unsigned seed = 17;
};

// `dense`: the cloud's points off the organ (or all of them) [SfM units]; `organ_mm`: the organ
// surface posed by the initialisation [mm, the scaled SfM world]; s0 the initial scale [mm per
// SfM unit]; `camera_sfm` a camera centre that saw the organ [SfM units]: the organ's side of
// the plane is the camera's (the initial pose can put the organ's centroid through it).
SupportPlane FitSupportPlane(const io::PointCloud& dense, const geometry::TriMesh& organ_mm, double s0,
                             const Eigen::Vector3d& camera_sfm, const SupportOptions& options = SupportOptions());

}  // namespace resectar::reg
