// The stereo guidance layers of a case (issue 19), drawn on the monitor's views from what the
// stereo commands recorded:
// - the safety layer: the safety area, its volume tinted by the gauge's band, the instruments'
//   tips and the distance gauge (seed 000 §2.2.5, Fig. 8), per live-video frame, from
//   `safety-volume`'s safety/ folder;
// - the deformation alarm: "tissue deforming — re-register" on the frames where `roi-track`'s
//   thin-plate spline bent past its threshold (seed 001's non-affine part; roi/track.csv), the
//   sign that the rigid tracking of the registered model no longer holds.
// Used by `safety-volume` itself (DrawSafetyEye), by `overlay --safety` (both eyes) and by the
// GUI's Live AR step (the left eye, when the case's own live video plays).
#pragma once

#include <cmath>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace resectar::track {

// What one eye shows of the safety layer in one frame.
struct SafetyEyeDrawing {
  cv::Mat volume;                        // CV_8U, the volume's image area in this eye; empty: none shown
  std::vector<Eigen::Vector2d> polygon;  // the tracked area's outline [raw px]; empty: not drawn
  std::vector<Eigen::Vector3d> tips;     // instrument tips in this eye's camera [mm]
  double distance_mm = std::nan("");     // the gauge: the nearest tip to the surface; NaN: no reading
  std::string caption;                   // a status line at the bottom left (empty: none)
  bool caption_alert = false;            // the caption in red (the area is lost)
};

// Draws it onto a raw (distorted) image of that eye with the eye's K and distortion. The volume
// is tinted green, amber or red by the gauge's band [near_mm, far_mm].
void DrawSafetyEye(cv::Mat* image, const SafetyEyeDrawing& drawing, const cv::Mat& K, const cv::Mat& distortion,
                   double near_mm, double far_mm);

// The banner of the deformation alarm across the top of an image.
void DrawDeformationAlarm(cv::Mat* image, double non_affine);

// The safety layer of a case, read back from safety/ (track.csv, safety.json, clouds/, and
// tool_tips.csv when the run had instrument tips) and the case's stereo calibration.
class SafetyLayer {
 public:
  // True when the case has a safety-volume result.
  static bool Available(const std::filesystem::path& case_dir);
  // Throws base::InputError / base::FormatError naming the file that is missing or malformed.
  explicit SafetyLayer(const std::filesystem::path& case_dir);
  ~SafetyLayer();
  SafetyLayer(const SafetyLayer&) = delete;
  SafetyLayer& operator=(const SafetyLayer&) = delete;

  // The live-video frames it covers (the area's frame to the run's last).
  int first_frame() const;
  int last_frame() const;
  // Draws live frame `frame` onto its raw left image, and onto the right one when given. False
  // (nothing drawn) for a frame the run did not cover. Not thread-safe (a cache of the clouds).
  bool Draw(int frame, cv::Mat* left, cv::Mat* right = nullptr);
  // The gauge's reading at `frame` [mm], NaN when none; its band ("safe", "warning", "danger"),
  // empty when none.
  double Distance(int frame) const;
  std::string Level(int frame) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The deformation alarm per live-video frame, read back from roi/track.csv.
class DeformationAlarm {
 public:
  static bool Available(const std::filesystem::path& case_dir);
  // Throws base::FormatError naming roi/track.csv when it is malformed.
  explicit DeformationAlarm(const std::filesystem::path& case_dir);
  // Whether the alarm is raised at `frame`, and the non-affine part there.
  bool Raised(int frame, double* non_affine = nullptr) const;
  int raised_frames() const;

 private:
  std::vector<std::pair<int, double>> raised_;  // frame, non-affine part (sorted by frame)
};

// The stereo layers a guidance view draws over a frame of the case's live video, as the overlay
// options ask (guide::OverlayOptions::safety, ::deformation_alarm) and as far as the case has
// the results: the one place `track`, `overlay`, `replay` and the GUI's Live AR step draw them.
class GuidanceLayers {
 public:
  GuidanceLayers() = default;
  // Reads what the options ask for and the case has. A result that is present but unreadable
  // throws (base::Error naming the file); a missing one is not drawn. `require_safety`: throw
  // base::InputError when the safety layer is asked for and the case has no safety/ result.
  GuidanceLayers(const std::filesystem::path& case_dir, bool safety, bool deformation_alarm, bool require_safety = false);
  bool empty() const { return !safety_ && !alarm_; }
  SafetyLayer* safety() const { return safety_.get(); }
  const DeformationAlarm* alarm() const { return alarm_.get(); }
  // Draws live frame `frame`'s layers onto its left image (and the right one when given), those
  // of them that `safety` / `alarm` leave on.
  void Draw(int frame, cv::Mat* left, cv::Mat* right = nullptr, bool safety = true, bool alarm = true) const;

 private:
  std::shared_ptr<SafetyLayer> safety_;
  std::shared_ptr<const DeformationAlarm> alarm_;
};

}  // namespace resectar::track
