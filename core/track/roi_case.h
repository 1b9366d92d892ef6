// `roi-track` on a stereo case (issue 19 item 3; seed 001): a region of interest clicked in the
// left image of live-video frame N is tracked in both eyes from that frame to the end
// (stereo_roi.h), and its point of interest is triangulated per frame.
//
// Writes roi/ (replaced as a whole, only when the run succeeds):
//   track.csv   per frame: frame, time_s, status per eye (tracked | recovered | lost), the point of
//               interest in the left camera of that frame [mm] (empty when not triangulated), its
//               pixel in each eye, the normalised residual and ESM iterations per eye, the
//               non-affine part (fraction of the region's side), the deformation alarm (0/1), the
//               3D patch strain (RMS relative change of the triangulated control points'
//               distances; a POI is not given above 8 %), and the control points of each eye;
//   roi.json    the request (frame, point, size, control points, thresholds), the reference
//               frame's POI, the calibration used, frame and alarm counts;
//   grid.avi    the left eye with the warped grid, the POI and the status (Motion JPEG);
//   motion.png  the POI's x, y, z against time, relative to the reference frame.
// The reference frame itself is row 1 of track.csv (status "reference").
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/base/progress.h"
#include "core/track/live.h"
#include "core/track/stereo_roi.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::track {

struct RoiCaseOptions {
  int frame = 0;                // live-video frame of the click
  std::string point;            // "X,Y": the point of interest, raw left pixel of that frame
  int size = 80;                // region side [px]
  int control_points = 4;       // 4, 9, 16, 25 or 36
  int max_frames = 0;           // stop after this many frames (0: to the end)
  double alarm = 0.02;          // deformation alarm: non-affine RMS / region side (stereo_roi.h)
  bool write_video = true;      // roi/grid.avi
  RoiTrackerOptions::Similarity similarity = RoiTrackerOptions::Similarity::kReverseScv;
  void Declare(base::OptionSet& set);
  bool Check() const;
  // The parsed point; throws base::InputError naming --point.
  Eigen::Vector2d Point() const;
};

LiveResult RunRoiTrack(const std::filesystem::path& case_dir, const RoiCaseOptions& options,
                       const base::Progress& progress = base::Progress());

// One row of roi/track.csv, as written and as `evaluate` reads it back.
struct RoiTrackRow {
  int frame = 0;
  double time_s = 0.0;
  std::string status_left, status_right;
  bool poi_valid = false;
  Eigen::Vector3d poi_mm = Eigen::Vector3d::Zero();
  Eigen::Vector2d poi_left_px = Eigen::Vector2d::Zero(), poi_right_px = Eigen::Vector2d::Zero();  // raw px
  double non_affine = 0.0;  // the warp's non-affine part (fraction of the region's side)
  bool alarm = false;       // the deformation alarm
};
// Throws base::FormatError naming the file and the line.
std::vector<RoiTrackRow> ReadRoiTrack(const std::filesystem::path& csv);

}  // namespace resectar::track
