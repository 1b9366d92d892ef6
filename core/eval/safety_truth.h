// The truth of a safety area on a phantom (issue 19 items 2 and 4; seed 000 §3): the tissue
// patch under a polygon drawn on the left image of one live frame, and its visible image area in
// any other frame (the per-frame "hand-labelled" mask the seed's precision and recall compare
// with), from the true intra-operative organ and the true live camera poses. Also the simulated
// operator's safety area (`safety-volume --simulate`): a round tissue patch near the image
// centre.
//
// The masks are rendered on demand from ground_truth/ rather than stored per frame by `phantom`:
// the area is the user's drawing, so its truth exists only once the area is drawn.
#pragma once

#include <memory>
#include <set>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/geometry/rasterizer.h"
#include "core/geometry/tri_mesh.h"
#include "core/io/calibration.h"

namespace resectar::geometry {
class LensDistortion;
}

namespace resectar::eval {

class SafetyTruth {
 public:
  // `organ` is the true intra-operative organ in the scene frame; `calibration` the case's.
  SafetyTruth(const geometry::TriMesh& organ, const io::Calibration& calibration);
  ~SafetyTruth();
  // The organ's vertices where a moving phantom has them in the frame about to be asked for
  // (io/tissue_motion.h); the faces, and the area's faces, stay.
  void SetShape(const Eigen::MatrixX3d& vertices);

  // The organ faces whose centre is seen inside `polygon` (raw left px) from camera_from_scene.
  void SetArea(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Isometry3d& camera_from_scene);
  const std::set<int>& faces() const { return faces_; }
  // The patch as its own (open) mesh, scene frame.
  geometry::TriMesh Patch() const;
  // The patch's visible pixels in the raw left image seen from camera_from_scene (CV_8U, 255).
  cv::Mat Mask(const Eigen::Isometry3d& camera_from_scene);

  // A round patch of `radius_mm` about the visible organ point nearest the image centre whose
  // surface faces the camera: its outline in the raw left image (convex, a few px resolution).
  // Empty when the organ is not in view.
  std::vector<Eigen::Vector2d> SimulateArea(const Eigen::Isometry3d& camera_from_scene, double radius_mm);

 private:
  geometry::TriMesh organ_;  // a copy: SetShape moves it
  io::Calibration calibration_;
  geometry::PinholeCamera pinhole_;
  std::unique_ptr<geometry::LensDistortion> lens_;
  geometry::RenderBuffers buffers_;
  std::set<int> faces_;
};

}  // namespace resectar::eval
