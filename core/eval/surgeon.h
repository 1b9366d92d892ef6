// The simulated surgeon of `simulate-study` (issue 10; core paper §3, Fig. 3): the resection
// each condition leads to, and its outcome against the TRUE tumour.
//
// The surgeon looks at the live frame through the true laparoscope; what the overlay draws at a
// pixel is reached by the true ray through that pixel (the marker instrument touches the tissue
// that is seen there). The cut is a cone from the incision port (the tool pivots about it):
//   TAV  — dots marked along the drawn guidance ring (`dots` of them, evenly along its largest
//          loop), each where the true ray through the ring's pixel meets the true organ, moved
//          by the hand's tangential jitter (N(0, hand_sigma_mm²) per axis); the cone runs from the
//          port through the dots' loop;
//   TB   — the tumour's blended image: its apparent centre (the mean pixel of the drawn tumour)
//          is taken for its position on the surface (the true ray through it meets the organ at
//          S), and the cut follows the port's ray through S with a circle of the tumour's radius
//          plus the margin there — the paper's Fig. 3 mistake when the port and the camera look
//          from different directions;
//   none — the tumour aimed at from memory of the MRI: the pre-operative centroid placed by the
//          organ's rigid pose (the deformation unknown) plus N(0, memory_sigma_mm²) per axis; the
//          cut follows the port's ray through it with the same circle.
// Outcome: negative when every vertex of the true tumour is inside the cone (the cut is taken
// deep enough), contact when some are, miss when none; the clearance is the smallest distance of
// a tumour vertex inside the cone to its wall (negative: the deepest tumour point outside it).
#pragma once

#include <optional>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/eval/study.h"
#include "core/geometry/tri_mesh.h"

namespace resectar::eval {

struct SurgeonModel {
  int dots = 10;                 // TAV: dots marked along the ring
  double hand_sigma_mm = 1.0;    // TAV: each dot's placement jitter on the surface (per tangential axis)
  double memory_sigma_mm = 5.0;  // none: the remembered tumour position's error (per axis)
};

// A resection cone: apex at the port, either circular (axis, half-angle) or through a loop of
// points (the TAV dots).
struct CutCone {
  Eigen::Vector3d apex = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  // unit, from the apex into the organ
  double half_angle = 0.0;                          // circular cones [rad]
  std::vector<Eigen::Vector3d> loop;                // loop cones: the marked points, in order
  // Signed distance of `x` from the cone's wall, measured in the plane through x perpendicular
  // to the axis (positive inside; for loop cones along the central projection onto the loop's
  // plane, scaled to x's depth). Points behind the apex are outside.
  double Clearance(const Eigen::Vector3d& x) const;
};

// A circular cone from `apex` through `target` with radius `radius_mm` at the target.
CutCone CircularCut(const Eigen::Vector3d& apex, const Eigen::Vector3d& target, double radius_mm);
// A cone from `apex` through the loop of points.
CutCone LoopCut(const Eigen::Vector3d& apex, std::vector<Eigen::Vector3d> loop);

struct ResectionOutcome {
  Outcome outcome = Outcome::kMiss;
  double inside_fraction = 0.0;  // of the tumour's vertices
  double clearance_mm = 0.0;     // min over the vertices of CutCone::Clearance
  double axis_miss_mm = 0.0;     // the tumour centroid's distance from the cone's axis
};
ResectionOutcome JudgeResection(const CutCone& cut, const geometry::TriMesh& true_tumour);

// Where the ray from `eye` along `direction` first meets `surface` (a one-pixel render); none
// when it misses.
std::optional<Eigen::Vector3d> FirstSurfaceHit(const geometry::TriMesh& surface, const Eigen::Vector3d& eye,
                                               const Eigen::Vector3d& direction);

// Points evenly spaced by arc length along a closed polyline.
std::vector<Eigen::Vector3d> EvenlyAlongLoop(const std::vector<Eigen::Vector3d>& loop, int n);

// The dots a surgeon marks: each drawn point (in the TRUE camera frame's pixel directions:
// `directions_camera`, unit or not) reached by the true ray from the camera at
// `scene_from_camera`, then jittered tangentially on the surface. Rays that miss are skipped.
std::vector<Eigen::Vector3d> MarkDots(const geometry::TriMesh& true_organ, const Eigen::Isometry3d& scene_from_camera,
                                      const std::vector<Eigen::Vector3d>& directions_camera, double hand_sigma_mm,
                                      std::mt19937& rng);

}  // namespace resectar::eval
