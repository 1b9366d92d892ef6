// The live AR loop of a registered case (core paper §2.4–2.5, DESIGN.md §3): `track` decodes
// the live video (or a camera), tracks the registered organ in every frame and composites the
// Tool Access Visualisation overlay, which is the whole loop the AR monitor runs; its speed
// figures measure that loop. `overlay` re-composites the tracked video into an overlay video
// and PNG frames from tracking/poses.csv, so what is written is what was tracked.
//
// A three-stage pipeline over the two cores: decoding, feature detection and matching + pose +
// compositing each run on their own thread, one frame apart. A file is processed frame by frame
// as fast as possible; `realtime` offers it at its own frame rate (or `realtime_fps`) and, like
// a camera device, drops frames rather than lag when processing falls behind.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "core/base/progress.h"
#include "core/guide/overlay.h"
#include "core/io/calibration.h"
#include "core/io/case_manifest.h"
#include "core/track/tracker.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::track {

// What the live loop needs from a registered case.
struct LiveCase {
  io::CameraIntrinsics camera;     // the live video's (left) camera, with its distortion
  double scale = 0.0;              // the registration's s [mm per SfM unit]
  guide::OverlayScene scene;       // registered surfaces and rings, reference frame
  std::vector<std::string> inputs;    // case-relative
  std::vector<std::string> warnings;
};

// Reads registration/ (organ, tumours, margins, rings.json — computed here when a registration
// written before rings existed lacks it), the calibration and case.json. Throws
// base::InputError when the case has no registration, base::Error for malformed files.
LiveCase LoadLiveCase(const std::filesystem::path& case_dir);

// The feature database of the case (tracker.h): the posed keyframes' undistorted images under
// (R_i, s·t_i), the registered organ, and cloud/dense.ply × s (else the sparse SfM points) as
// the surroundings. Throws base::InputError when keyframes or images are missing.
FeatureDatabase BuildCaseDatabase(const std::filesystem::path& case_dir, const LiveCase& live,
                                  const DatabaseOptions& options, std::vector<std::string>* inputs = nullptr);

struct TrackCaseOptions {
  std::string video;        // a video file instead of the case's live video
  int camera = -1;          // a camera device /dev/videoN instead (>= 0)
  bool realtime = false;    // pace a file at its frame rate, dropping frames when behind
  double realtime_fps = 0;  // with realtime: offer the frames at this rate instead [1/s] (0: the file's)
  int max_frames = 0;       // stop after this many frames (0: all)
  bool composite = true;    // composite the overlay of every frame (the AR loop)
  bool record = false;      // record the session into CASE/sessions/<UTC>/ (session.h)
  std::string note;         // with record: a note stored as the session's first event
  TrackerOptions tracker;
  DatabaseOptions database;
  guide::OverlayOptions overlay;
  // The flags of `track` (and the GUI's Live AR form).
  void Declare(base::OptionSet& set);
  bool Check() const;
};

struct LiveResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs, outputs, warnings;  // case-relative where inside the case
};

// Writes tracking/poses.csv and tracking/source.json (the video tracked, frame count, fps), and
// with `record` a session folder (session.h; kept, to its last frame, when the run is cut short).
// Throws base::Error for unusable input (no registration, a video that will not open).
LiveResult RunTrack(const std::filesystem::path& case_dir, const TrackCaseOptions& options,
                    const base::Progress& progress = base::Progress());

// One row of tracking/poses.csv.
struct TrackedFrame {
  int frame = 0;
  double time_s = 0.0;
  TrackStatus status = TrackStatus::kLost;
  Eigen::Isometry3d camera_from_reference = Eigen::Isometry3d::Identity();
  int inliers = 0, ransac_inliers = 0, organ_inliers = 0, matches = 0;
  double reprojection_px = 0.0, latency_ms = 0.0;
  double pose_sigma_px = 0.0;  // TrackResult::pose_sigma_px (∞ when not computed; 0 in files written before it)
};
// Throws base::IoError / FormatError naming the file and line.
std::vector<TrackedFrame> ReadTrackedPoses(const std::filesystem::path& path);

// The video tracked (tracking/source.json): a path (case-relative when inside the case) or
// "camera:N".
// Whether `video` is the case's own live video (manifest.live_video): the stereo layers
// (safety_layer.h) are indexed by its frames and drawn over it only.
bool IsCaseLiveVideo(const std::filesystem::path& case_dir, const io::CaseManifest& manifest, const std::filesystem::path& video);

struct TrackSource {
  std::string video;
  int frame_count = 0;
  double fps = 0.0;
};
TrackSource ReadTrackSource(const std::filesystem::path& case_dir);

struct OverlayCaseOptions {
  std::vector<int> frames;   // also write these frames as PNG
  int every = 0;             // and every Nth frame (0: none)
  bool write_video = true;   // overlay/overlay.avi (Motion JPEG at the video's rate)
  guide::OverlayOptions overlay;
  // The flags of `overlay`.
  void Declare(base::OptionSet& set);
  bool Check() const;
};

// The overlay's drawing flags (layers, opacities, port), shared by `track`, `overlay` and the
// GUI's layer controls.
void DeclareOverlayOptions(base::OptionSet& set, guide::OverlayOptions& o);

// Composites the tracked video (tracking/source.json) with tracking/poses.csv into overlay/:
// overlay.avi, frame_NNNNNN.png, rings.json (the 3D ring polylines drawn, reference frame).
// Written to overlay.partial/ and moved in at the end, so a failure keeps an earlier overlay.
LiveResult RunOverlay(const std::filesystem::path& case_dir, const OverlayCaseOptions& options,
                      const base::Progress& progress = base::Progress());

// The status line shown on a frame.
std::string StatusText(const TrackResult& r);

}  // namespace resectar::track
