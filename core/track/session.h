// Recorded live sessions (issue 10; core paper §3: the ex-vivo study's AR sessions, where the
// surgeon marked dots along the guidance ring before resecting). `track --record` and the GUI's
// Record button write CASE/sessions/<UTC>/:
//   session.json  the header: the source (the case's video by reference and SHA-256, or a camera
//                 whose raw frames go to source.avi), the registration's and model's SHA-256, the
//                 overlay settings at the start, the program version; rewritten at the end with
//                 ended_utc and the frame count (a session cut short has neither);
//   frames.csv    per frame: its index and video time, the wall time since the start, the
//                 tracking status, the pose (%.17g: the exact doubles), the tracker's counts,
//                 the latency, and the fingerprint of the composited frame that was shown;
//   events.jsonl  timestamped user events, one JSON object per line: "settings" (the complete
//                 overlay settings after a change, with what changed), "marker" (a dot placed on
//                 the live view: its pixel, the surface point under it in the reference frame,
//                 its distance to the nearest guidance ring), "note" (free text).
// Both logs are append-only: each row is one write(2) followed by fdatasync(2), so a crash (or
// kill -9) loses at most the row being written, and the reader drops a last row without its
// newline. A session cut short replays up to its last complete frame.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/base/progress.h"
#include "core/guide/overlay.h"
#include "core/track/tracker.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::track {

// A 64-bit FNV-1a fingerprint of an image's pixels (row by row, 8 bytes at a time), and of its
// size and type: what was shown, to check a replay against. ~0.5 ms for 1280×720 BGR.
std::uint64_t ImageFingerprint(const cv::Mat& image);

struct SessionHeader {
  int schema_version = 1;
  std::string started_utc, ended_utc;  // ended empty: the session was cut short
  std::string source_kind = "file";    // "file" or "camera"
  std::string video;                   // file: case-relative (or absolute) path; camera: "source.avi" in the session
  std::string video_sha256;            // file: the video's SHA-256 at the start
  std::string source_codec;            // camera: the FourCC source.avi was written with
  int camera = -1;
  double fps = 0.0;
  int width = 0, height = 0;
  nlohmann::json hashes = nlohmann::json::object();  // case-relative file → SHA-256 (registration, model)
  nlohmann::json overlay = nlohmann::json::object(); // DeclareOverlayOptions' JSON at the start
  std::string version;
  int frames = 0;  // written at the end
  nlohmann::json ToJson() const;
  static SessionHeader FromJson(const nlohmann::json& j, const std::string& source);
};

struct SessionFrame {
  int frame = 0;
  double time_s = 0.0;  // the frame's time in the video
  double wall_s = 0.0;  // since the session started
  TrackStatus status = TrackStatus::kLost;
  Eigen::Isometry3d camera_from_reference = Eigen::Isometry3d::Identity();
  int inliers = 0, ransac_inliers = 0, organ_inliers = 0, matches = 0;
  double reprojection_px = 0.0, latency_ms = 0.0;
  std::uint64_t shown = 0;  // ImageFingerprint of the composited frame (0: none composited)
  // The tracker's result as the overlay's status line needs it.
  TrackResult AsTrackResult() const;
  // The row of a tracked frame (what `track` and the Live step record).
  static SessionFrame Of(int frame, double time_s, double wall_s, const TrackResult& tr, double latency_ms, std::uint64_t shown);
};

struct SessionEvent {
  double wall_s = 0.0;  // since the session started
  int frame = 0;        // the first frame shown with it in force
  std::string type;     // "settings", "marker", "note"
  nlohmann::json data = nlohmann::json::object();
};

// A dot the surgeon placed on the live view.
struct SessionMarker {
  int frame = 0;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();         // distorted live-video pixel
  Eigen::Vector3d point_mm = Eigen::Vector3d::Zero();      // the surface point under it, reference frame
  double ring_distance_mm = -1.0;                          // to the nearest ring of the tumour (−1: none)
  std::string tumour;                                      // that ring's tumour
};

class SessionRecorder {
 public:
  // Creates CASE/sessions/<started_utc>/ (a "-2", "-3" … suffix when taken) and writes the
  // header. Throws base::IoError.
  SessionRecorder(const std::filesystem::path& case_dir, SessionHeader header);
  ~SessionRecorder();
  SessionRecorder(const SessionRecorder&) = delete;
  SessionRecorder& operator=(const SessionRecorder&) = delete;

  const std::filesystem::path& dir() const;
  const SessionHeader& header() const;
  double Elapsed() const;  // wall seconds since the start
  // A camera session's raw frame, before its AddFrame (into source.avi). Throws IoError.
  void AddSourceFrame(const cv::Mat& bgr);
  void AddFrame(const SessionFrame& f);
  void AddEvent(const SessionEvent& e);
  int frames() const;
  // Writes ended_utc and the frame count into session.json (atomically).
  void Finish();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The header for a session of `case_dir`: the hashes of its registration and model files, the
// program version, the overlay settings.
SessionHeader NewSessionHeader(const std::filesystem::path& case_dir, const guide::OverlayOptions& overlay);

// The overlay settings as JSON (DeclareOverlayOptions' names) and back. Throws FormatError.
nlohmann::json OverlaySettingsJson(const guide::OverlayOptions& o);
guide::OverlayOptions OverlaySettingsFromJson(const nlohmann::json& j, const std::string& source);

struct RecordedSession {
  std::filesystem::path dir, case_dir;
  SessionHeader header;
  std::vector<SessionFrame> frames;  // complete rows only, in order
  std::vector<SessionEvent> events;
  std::vector<SessionMarker> markers;
  bool cut_short = false;            // no end in the header, or a partial last row
  std::vector<std::string> warnings;
  // The overlay settings in force at a frame: the start's, then each "settings" event up to it.
  guide::OverlayOptions SettingsAt(int frame) const;
};
// Throws base::IoError / FormatError naming the file and line.
RecordedSession ReadSession(const std::filesystem::path& dir);

}  // namespace resectar::track

namespace resectar::track {

// The marker dots placed so far, drawn on a confident frame under `camera_from_reference` (a
// filled dot with a dark rim, at the video's distortion): the live view and the replay draw them
// with this one function, so a replay shows them where they were seen.
void DrawSessionMarkers(cv::Mat* frame, const io::CameraIntrinsics& camera, const Eigen::Isometry3d& camera_from_reference,
                        const std::vector<SessionMarker>& markers, int up_to_frame);

// The marker a click at `pixel` (distorted live-video pixel) places under the pose: the first
// point of `scene.organ` on the pixel's ray (reference frame), and its distance to the nearest
// ring drawn under `overlay` (its port; a ring's loops as polylines) with that ring's tumour.
// None when the ray misses the organ.
std::optional<SessionMarker> MarkerAt(const guide::OverlayScene& scene, const io::CameraIntrinsics& camera,
                                      const Eigen::Isometry3d& camera_from_reference, const Eigen::Vector2d& pixel,
                                      const guide::OverlayOptions& overlay, int frame);

enum class ReplayVisualisation { kRecorded, kBlendingOnly, kNone };

// Layers a replay may turn off beyond the visualisation (each on = as recorded).
struct ReplayLayers {
  bool organ_wireframe = true, margin_wireframe = true, tumours = true, rings = true, legend = true, markers = true;
  bool all() const { return organ_wireframe && margin_wireframe && tumours && rings && legend && markers; }
};

// A recorded session's frames rendered on demand, in any order (the GUI's Replay step; `replay`
// renders through it too): the source frame decoded (read on for a short step forward, a seek
// otherwise), composited with the settings in force at that frame under the recorded pose and
// status, with the marker dots placed so far. Throws base::Error as RunReplay does.
class SessionPlayer {
 public:
  explicit SessionPlayer(const std::filesystem::path& session_dir);
  ~SessionPlayer();
  SessionPlayer(const SessionPlayer&) = delete;
  SessionPlayer& operator=(const SessionPlayer&) = delete;
  const RecordedSession& session() const;
  const std::vector<std::string>& warnings() const;  // the session's and a changed case's
  const std::filesystem::path& video_path() const;
  // Recorded row `row` (index into session().frames) as it is shown with `v` and `layers`; an
  // empty Mat when the source ends early.
  cv::Mat Render(std::size_t row, ReplayVisualisation v = ReplayVisualisation::kRecorded, const ReplayLayers& layers = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct ReplayOptions {
  std::string session;  // CASE/sessions/<UTC>
  std::string out;      // "" = SESSION/replay
  ReplayVisualisation visualisation = ReplayVisualisation::kRecorded;
  std::vector<int> frames;  // also write these video frames as PNG
  int every = 0;            // and every Nth
  bool write_video = true;  // replay.avi (Motion JPEG at the source's rate)
  void Declare(base::OptionSet& set);
  bool Check() const;
};

struct ReplayResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs, outputs, warnings;  // case-relative
};

// Re-renders a recorded session: each recorded frame of the source composited as it was shown
// (the pose, status and settings then in force, the marker dots placed so far), or with the
// tumour blending only (tb: no rings, no margins), or nothing of the model (none). With the
// recorded visualisation each frame's fingerprint is compared with the one shown live. Frames
// dropped live repeat the last one shown in replay.avi. Written to a staged folder and moved in
// at the end. Throws base::Error when the session, its video or its case cannot be read.
ReplayResult RunReplay(const ReplayOptions& options, const base::Progress& progress = base::Progress());

}  // namespace resectar::track
