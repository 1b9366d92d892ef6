// The AR overlay of Tool Access Visualisation (core paper §2.5, DESIGN.md §4): on each live
// frame, under the tracked camera_from_reference, the registered tumours solid with transparent
// blending, organ and margins as wireframes, and each tumour's guidance ring bold — the parts
// of a ring hidden from the laparoscope behind the organ dashed — with a legend (tumour names,
// margin width, the port) and the tracking status. When tracking is not confident nothing of
// the model is drawn, only a status saying so: a wrong overlay is worse than none.
//
// Drawn with OpenCV on the CPU (core/ has no rendering modules, DESIGN.md §1), at the video's
// own distortion: every vertex goes through cv::projectPoints with the calibration's
// coefficients, so the overlay sits on the recorded (distorted) frame without undistorting it.
// The cost per 1280×720 frame is a few milliseconds: the wireframes are decimated once, the
// hidden-ring test renders the organ's depth at a quarter of the resolution.
#pragma once

#include <memory>

#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/geometry/tri_mesh.h"
#include "core/guide/rings.h"
#include "core/io/calibration.h"
#include "core/io/ports.h"

namespace resectar::guide {

struct OverlayTumour {
  std::string name;                  // as in case.json ("T1")
  geometry::TriMesh tumour, margin;  // reference frame [mm]
  double margin_mm = 5.0;            // the margin's width [mm]
};

// One tumour's ring from one port, in the frame of the surfaces it was computed on.
struct OverlayRing {
  int tumour = 0;      // index into the tumours
  std::string port;    // the port's name (ports.json)
  RingResult ring;
};

// Every tumour × port ring, the ports' positions in the surfaces' frame. Each ring treats the other tumours (their surfaces, not margins)
// as obstacles: a tool that must pass through another tumour cannot take that path.
std::vector<OverlayRing> ComputeRings(const geometry::TriMesh& organ, const std::vector<OverlayTumour>& tumours,
                                      const std::vector<io::Port>& ports, const RingOptions& options = {});

// {"frame": frame, "rings": [{"tumour", "port", "status", "message", "perimeter_mm",
// "loops": [[[x, y, z], ...], ...]}]} — the layout of the phantom's ground_truth/rings.json.
nlohmann::json RingsToJson(const std::vector<OverlayRing>& rings, const std::vector<OverlayTumour>& tumours,
                           const std::string& frame);
// Reads that layout back; tumours are matched by name (or by index when `names` is empty).
// Throws base::FormatError naming `source` and the field.
std::vector<OverlayRing> RingsFromJson(const nlohmann::json& j, const std::vector<std::string>& names,
                                       const std::string& source);

struct OverlayScene {
  geometry::TriMesh organ;  // the registered organ surface, reference frame [mm]
  std::vector<OverlayTumour> tumours;
  std::vector<OverlayRing> rings;
};

struct OverlayOptions {
  double tumour_alpha = 0.55;      // opacity of the solid tumours
  double wire_alpha = 0.45;        // opacity of the organ and margin wireframes
  int organ_wire_triangles = 1200; // the organ's wireframe is decimated to about this
  int margin_wire_triangles = 240; // each margin's wireframe
  int ring_thickness_px = 3;
  double hidden_tolerance_mm = 2.0;  // a ring point this far behind the organ's visible surface is hidden
  int visibility_downsample = 4;     // the hidden-ring depth test renders at 1/this resolution
  bool organ_wireframe = true;
  bool margin_wireframe = true;
  bool legend = true;
  bool tumours = true;              // the blended tumours (TB)
  bool rings = true;                // the guidance rings (TAV)
  std::string port;                // draw this port's rings; empty: every port's
  // The stereo results' layers (issue 19), drawn by core/track (safety_layer.h GuidanceLayers)
  // on the case's own live video, not by OverlayRenderer.
  bool safety = false;              // safety-volume's safety area, volume and distance gauge
  bool deformation_alarm = true;    // roi-track's "tissue deforming - re-register" banner
  bool Check() const;
};

// The tracking state shown on the frame.
struct OverlayStatus {
  bool confident = false;   // only then is the model drawn
  std::string text;         // e.g. "tracking · 412 inliers · 0.8 px"
};

class OverlayRenderer {
 public:
  // `camera`: the live video's intrinsics with its distortion.
  OverlayRenderer(OverlayScene scene, const io::CameraIntrinsics& camera, const OverlayOptions& options = {});
  ~OverlayRenderer();
  OverlayRenderer(const OverlayRenderer&) = delete;
  OverlayRenderer& operator=(const OverlayRenderer&) = delete;

  // Composites onto `frame` (8-bit BGR of the camera's size). Not thread-safe (scratch buffers).
  void Draw(cv::Mat* frame, const Eigen::Isometry3d& camera_from_reference, const OverlayStatus& status);

  // The rings drawn for `camera_from_reference` as image polylines (distorted pixels), one per
  // loop, with a flag per point: 1 seen, 0 hidden behind the organ, 2 outside the view (or
  // behind the camera; not drawn). For tests and evaluation.
  struct ProjectedLoop {
    int ring = 0;  // index into scene().rings
    std::vector<cv::Point2f> px;
    std::vector<unsigned char> visible;
  };
  std::vector<ProjectedLoop> ProjectRings(const Eigen::Isometry3d& camera_from_reference);

  const OverlayScene& scene() const { return scene_; }
  static cv::Scalar TumourColour(int index);  // BGR

 private:
  struct Legend {
    cv::Mat image;
    cv::Point at;
    bool empty() const { return image.empty(); }
    void Paste(cv::Mat* frame) const;
  };
  Legend RenderLegend(const cv::Size& size) const;
  struct Impl;
  OverlayScene scene_;
  io::CameraIntrinsics camera_;
  OverlayOptions options_;
  std::unique_ptr<Impl> impl_;  // owned: a throwing constructor frees it
};

}  // namespace resectar::guide
