// `reconstruct`: exploratory video → keyframes → COLMAP SfM → dense cloud (core paper §2.3,
// DESIGN.md §3/§4), or with a stereo laparoscope, keyframe stereo pairs in millimetres. Writes
// keyframes/ (keyframes.json + undistorted images), sfm/ (the COLMAP workspace) and
// cloud/dense.ply, all staged in a hidden folder and moved into the case only when complete.
// With --poses direct (stereo): no COLMAP; the odometry's pose of every tracked frame goes to
// keyframes/trajectory.csv (the pose CSV of io/pose_csv.h: camera_from_world, the world = the
// first frame's left camera, mm),
// the keyframes take theirs from it (scale 1 mm per unit), sfm/ is left empty.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/progress.h"
#include "core/recon/dense.h"
#include "core/recon/direct_odometry.h"
#include "core/recon/keyframes.h"
#include "core/recon/sfm.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::recon {

// How the exploration video holds stereo: two files in case.json (auto), none, one video with
// the eyes side by side or interlaced by rows.
enum class StereoMode { kAuto, kOff, kSideBySide, kInterlaced };
const char* ToString(StereoMode m);

// Where the keyframes' poses come from: COLMAP SfM on the keyframes (the core paper §2.3), or
// the binocular direct odometry over every frame (seed 002 §3.4; stereo only, in mm, no COLMAP).
enum class PoseSource { kSfm, kDirect };

struct ReconstructOptions {
  PoseSource poses = PoseSource::kSfm;
  DirectOdometryOptions odometry;
  KeyframeOptions keyframes;
  SfmOptions sfm;
  DenseOptions dense;
  StereoMode stereo = StereoMode::kAuto;
  bool retry = true;            // when SfM fails, double the intervals and retry once (§2.3)
  double min_texture = 50.0;    // keyframes' median corners per megapixel below this: refuse
  // The flags of `reconstruct` (and the GUI's Reconstruct form).
  void Declare(base::OptionSet& set);
  bool Check() const;
};

struct ReconstructResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs, outputs;  // case-relative
  std::vector<std::string> warnings;
};

// Throws base::Error for bad input (no exploration video, unreadable files, missing colmap);
// SfM failures are a result with ok == false, and leave the case's earlier results untouched.
ReconstructResult RunReconstruct(const std::filesystem::path& case_dir, const ReconstructOptions& options,
                                 const base::Progress& progress = base::Progress(),
                                 const std::function<void(const std::string&)>& log_line = {});

// keyframes/keyframes.json of a case: the posed keyframes with camera_from_world [SfM units].
struct KeyframeRecord {
  int frame = 0;
  double time_s = 0.0, score = 0.0;
  std::string image;  // case-relative
  Eigen::Isometry3d camera_from_world = Eigen::Isometry3d::Identity();
};
std::vector<KeyframeRecord> ReadKeyframes(const std::filesystem::path& case_dir);

// keyframes.json's camera: K of the undistorted keyframe images (`fallback`, the calibration's,
// when the file names none) and the stereo scale [mm per SfM unit] (0 for a mono reconstruction).
struct KeyframeCamera {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  double stereo_scale = 0.0;
};
KeyframeCamera ReadKeyframeCamera(const std::filesystem::path& case_dir, const Eigen::Matrix3d& fallback);

}  // namespace resectar::recon
