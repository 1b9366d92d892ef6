// `safety-volume` on a stereo case (issue 19 item 2; seed 000, EnViSoRS): a safety area drawn on
// the left image of live-video frame N is tracked to the end of the video (safety.h
// AreaTracker), reconstructed by the project's stereo depth (census + the EnViSoRS refinement,
// at 288 px high) in a worker thread while the loop carries the last cloud forward (§2.3), and a
// safety volume fitted to it; each instrument tip's distance to the volume and to the
// reconstructed surface drives a gauge that warns in [2, 20] mm (§2.2.5).
//
// The cloud is carried from its reconstruction frame k to the current frame by the rigid motion
// that PnP finds between the tracked corners' 3D positions at k (from k's depth map) and their
// pixels now. The seed carries it by the area's homography restricted to an in-plane rotation and
// translation; PnP on the same corners gives the full 6-DoF motion, depth changes included.
//
// Writes safety/ (replaced as a whole, only when the run succeeds):
//   track.csv   per frame: frame, time_s, status (reference | tracked | redetected | lost),
//               corners and homography inliers, the volume's reconstruction frame and the carry's
//               PnP inliers, the volume (centre, semi-axes, axes as a quaternion) and
//               current_from_volume (r00..r22, tx, ty, tz) in the left camera of the frame, the
//               gauge (nearest tool, its distance to the volume and to the surface, level), per
//               tool its two distances, and the polygon ("x:y;x:y;…", raw left px). Volume and
//               distance cells are empty while the area is lost (nothing is shown then).
//   clouds/frame_NNNNNN.ply  each reconstruction's surface points, left camera of frame N [mm];
//   area.json   the safety area used (frame, polygon);
//   safety.json the request, counts, timings (loop fps, reconstruction ms), the calibration;
//   overlay.avi both eyes side by side: the area, the volume's projection, the tool tips and the
//               gauge (Motion JPEG).
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/base/progress.h"
#include "core/track/live.h"
#include "core/track/safety.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::track {

// The drawn safety area: a polygon on the left image of live-video frame `frame`.
struct SafetyArea {
  int frame = 0;
  std::vector<Eigen::Vector2d> polygon;  // raw left px
};
// area.json: {"frame": N, "polygon": [[x, y], …]} (≥ 3 vertices). Throws base::FormatError
// naming the file and the field.
SafetyArea ReadSafetyArea(const std::filesystem::path& path);
std::string SafetyAreaJson(const SafetyArea& area);

// An instrument tip per frame, in the left camera of that frame [mm]:
// CSV "frame,tool,x_mm,y_mm,z_mm" (a header line first). Throws base::FormatError naming the
// file and the line.
using ToolTips = std::map<int, std::vector<std::pair<int, Eigen::Vector3d>>>;  // frame → (tool, tip)
ToolTips ReadToolTips(const std::filesystem::path& path);

struct SafetyCaseOptions {
  std::string area;              // area.json (relative to the working directory)
  bool simulate = false;         // the area from a phantom's ground truth (pipeline)
  int frame = 0;                 // with --simulate: the live-video frame the area is drawn on
  double radius_mm = 8.0;        // with --simulate: the tissue patch's radius
  std::string tool_tips;         // tool tips CSV; with --simulate a phantom's ground_truth/tool_tips.csv
  VolumeShape shape = VolumeShape::kEllipsoid;
  double offset_mm = 2.0;        // the offset surface's margin
  double near_mm = 2.0, far_mm = 20.0;  // the gauge's band
  int height = 288;              // matching height of the reconstruction [px] (seed 000 §2.3)
  // 0: reconstruct in a worker thread whenever it is free (the seed's loop; which frames get a
  // reconstruction then depends on the machine's speed). N > 0: reconstruct every N-th tracked
  // frame on the loop's thread (repeatable runs, for tests and comparisons).
  int reconstruct_every = 0;
  // Frames at the video's rate, as a live scope delivers them (the worker then lands a
  // reconstruction every frame or two); off: as fast as the loop goes, so that from a file a
  // reconstruction spans many frames and the carried volume ages accordingly.
  bool realtime = true;
  int max_frames = 0;            // stop after this many frames (0: to the end)
  bool write_video = true;
  void Declare(base::OptionSet& set);
  bool Check() const;
};

LiveResult RunSafetyVolume(const std::filesystem::path& case_dir, const SafetyArea& area, const SafetyCaseOptions& options,
                           const base::Progress& progress = base::Progress());

// One row of safety/track.csv, as `evaluate` reads it back.
struct SafetyTrackRow {
  int frame = 0;
  std::string status;
  int volume_frame = -1;                  // -1: no volume shown in this frame
  Eigen::Vector3d centre = Eigen::Vector3d::Zero(), radii = Eigen::Vector3d::Zero();
  Eigen::Matrix3d axes = Eigen::Matrix3d::Identity();  // columns, current left camera
  Eigen::Matrix4d current_from_volume = Eigen::Matrix4d::Identity();
  std::map<int, std::pair<double, double>> tools;  // tool → (to volume, to surface) [mm]
  std::vector<Eigen::Vector2d> polygon;
};
std::vector<SafetyTrackRow> ReadSafetyTrack(const std::filesystem::path& csv);

// safety/clouds/frame_NNNNNN.ply, the reconstruction of frame N, relative to the case.
std::string SafetyCloudPath(int frame);
// Its points [mm, the left camera of frame N]; empty when the case has no such file. Throws
// base::Error for a file that cannot be read.
std::vector<Eigen::Vector3d> ReadSafetyCloud(const std::filesystem::path& case_dir, int frame);

}  // namespace resectar::track
