// An incision port estimated from tool shafts seen in keyframes (issue 15; the core paper's
// future work, §4: "estimating the ports from the tools"). A rigid shaft pivots about its
// port, so every view of it constrains the port to one plane: the plane through the camera
// centre and the shaft's axis. The operator marks the shaft's two edges in a keyframe; each
// edge and the camera centre span a plane tangent to the cylinder, and the axis lies in the
// plane bisecting those two (exact for a cylinder under perspective; the image mid-line of the
// edges is not). The port is the least-squares point of all the planes, weighted by how far a
// click error moves each plane at the port's distance from that camera; three planes whose
// normals span space are the minimum (two views of one shaft give only its axis), and the
// uncertainty is the weighted solution's covariance under that click error. The error grows
// with the extrapolation: a click moves its ray by σ/f, which turns the plane about the other
// end's ray, so a point at α ray1 + β ray2 from the camera moves by √(α² + β²)·σ/f (halved in
// variance by the two edges); the port usually lies far beyond the marked stretch of shaft.
//
// Written here rather than with OpenCV: cv::triangulatePoints takes point correspondences, and a
// shaft's edges have none along their length.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace resectar::recon {

// One shaft marked in one keyframe: two points on each edge [px, undistorted image].
struct ShaftMark {
  int frame = 0;
  std::array<Eigen::Vector2d, 2> edge_a, edge_b;
};

// The plane n·x = d [reference frame, mm] holding the shaft's axis seen by camera
// (K, camera_from_reference), and the camera centre.
struct ShaftPlane {
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  double offset = 0.0;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  // the camera centre
  double focal_px = 1.0;
  Eigen::Vector3d ray1 = Eigen::Vector3d::UnitX(), ray2 = Eigen::Vector3d::UnitY();  // toward the marked axis' two ends
  int frame = 0;
};
ShaftPlane PlaneOfShaft(const ShaftMark& mark, const Eigen::Matrix3d& K, const Eigen::Isometry3d& camera_from_reference);

struct PortEstimate {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // reference frame [mm]
  Eigen::Vector3d sigma_mm = Eigen::Vector3d::Zero();  // 1-σ along the covariance's axes, largest first
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  std::vector<double> residual_mm;                     // each plane's distance from the position
  double conditioning = 0.0;                           // smallest / largest eigenvalue of Σ n nᵀ
};

// Throws base::InputError when the planes do not fix a point (fewer than three, or their
// normals nearly coplanar: all views of one shaft position, or shafts in one plane).
PortEstimate EstimatePort(const std::vector<ShaftPlane>& planes, double click_sigma_px = 1.5);

}  // namespace resectar::recon
