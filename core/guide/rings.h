// Tool Access Visualisation rings (core paper §2.5, DESIGN.md §4): the margin surface of a
// tumour projected onto the organ surface with the centre of projection at the incision port.
// The ring is the boundary of the organ-surface region whose rays from the port pass through
// the margin: the line the surgeon should cut along when the tool comes in from that port. It
// is in general not a circle (an oblique port gives an ellipse-like curve) and a lobulated
// margin can give several loops.
//
// Computed once per registration in the frame of the given surfaces (the reference frame, or
// the phantom's scene frame for its truth), by rendering organ and margin from a virtual
// camera at the port with the CPU rasterizer and lifting the region's boundary pixels to the
// organ surface; only re-projected per live frame.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/geometry/tri_mesh.h"

namespace resectar::guide {

struct RingOptions {
  int resolution = 1024;        // virtual camera image side [px]
  double window_factor = 1.25;  // field of view as a multiple of the margin's angular extent
  double spacing_mm = 0.5;      // spacing of the ring polyline's points [mm]
  double min_loop_mm = 2.0;     // loops shorter than this are dropped (pixel noise) [mm]
  bool Check() const;
};

enum class RingStatus {
  kOk,
  kOffOrgan,  // part of the tool path through the margin misses the organ: no ring is drawn
  kBlocked,   // another structure lies between the port and the margin (ring still computed)
  kNoRegion,  // the margin is not seen from the port at all (port inside or behind it)
};
const char* RingStatusName(RingStatus s);

// One closed 3D polyline on the organ surface (first point not repeated at the end).
using RingLoop = std::vector<Eigen::Vector3d>;

struct RingResult {
  RingStatus status = RingStatus::kNoRegion;
  std::string message;
  std::vector<RingLoop> loops;  // largest first
  double perimeter_mm = 0.0;    // all loops
  double off_organ_fraction = 0.0;  // share of the margin's projection not on the organ
  double blocked_fraction = 0.0;    // share of the region where an obstacle comes first
};

// `organ`, `margin` and `obstacles` closed surfaces [mm] in one frame, `port` [mm] in it.
// Obstacles are other structures the tool must not pass through (other tumours, vessels).
RingResult ComputeGuidanceRing(const geometry::TriMesh& organ, const geometry::TriMesh& margin,
                               const Eigen::Vector3d& port,
                               const std::vector<const geometry::TriMesh*>& obstacles = {},
                               const RingOptions& options = {});

}  // namespace resectar::guide
