// Periodic tissue motion in a phantom's live video, and its per-frame truth (issue 19 item 4):
// `phantom --motion heartbeat|breathing` moves the organ's material points by
//   d(p, frame) = u(frame) · g(p),
// u a periodic path in the scene frame [mm] (zero at live frame 0, so that frame 0 is the state
// the exploration saw), g ∈ [0, 1] a smooth spatial profile:
// - heartbeat: seed 001 §3.3.2's calf-heart trajectory (per axis a beat and its first harmonic,
//   10.4 × 7.8 × 8.0 mm peak to peak at 72 bpm by default), under a Gaussian bump (σ 25 mm)
//   about the tissue the scope looks at in live frame 0 — a local beating region;
// - breathing: a cranio-caudal slide with a lift (peak to peak `amplitude_mm`, 15 per minute by
//   default, a smoothed raised cosine), more at the organ's top than at its base (g 0.6 → 1).
// Written to ground_truth/tissue_motion.json: the kind, the parameters, the profile and u per
// live frame; `evaluate` moves its truth (the POI, the safety area) with it.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace resectar::io {

struct TissueMotion {
  enum class Kind { kNone, kHeartbeat, kBreathing };
  Kind kind = Kind::kNone;
  double amplitude_mm = 0.0;  // peak to peak of the path's largest axis (heartbeat) or of the slide (breathing)
  double rate_hz = 0.0;       // beats or breaths per second
  double fps = 15.0;          // the live video's frame rate
  // The profile: heartbeat — a Gaussian of sigma_mm about `centre`; breathing — 0.6 at
  // z ≤ z_low rising linearly to 1 at z ≥ z_high (scene frame, the tray at z = 0).
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double sigma_mm = 25.0;
  double z_low = 0.0, z_high = 1.0;
  std::vector<Eigen::Vector3d> path;  // u per live frame [mm], scene frame

  bool moving() const { return kind != Kind::kNone && !path.empty(); }
  // The default rate of a kind (1.2 Hz heartbeat, 0.25 Hz breathing) and amplitude (10.4 mm, 8 mm).
  static double DefaultRate(Kind kind);
  static double DefaultAmplitude(Kind kind);
  // u at time t [s] of a kind with an amplitude and a rate (u(0) = 0).
  static Eigen::Vector3d Path(Kind kind, double amplitude_mm, double rate_hz, double t);

  double Profile(const Eigen::Vector3d& rest) const;
  // Where the material point at `rest` (its live-frame-0 position) is at `frame`. Frames past the
  // path's end keep its last value.
  Eigen::Vector3d Moved(const Eigen::Vector3d& rest, int frame) const;
  Eigen::MatrixX3d Moved(const Eigen::MatrixX3d& rest, int frame) const;
  // The live-frame-0 position of the material point seen at `moved` in `frame` (the inverse of
  // Moved, by fixed-point iteration: the profile's gradient times |u| is well below 1).
  Eigen::Vector3d Rest(const Eigen::Vector3d& moved, int frame) const;
};

const char* ToString(TissueMotion::Kind kind);
// "none", "heartbeat", "breathing"; throws base::InputError for another word.
TissueMotion::Kind ParseTissueMotionKind(const std::string& word);

void WriteTissueMotion(const std::filesystem::path& json_path, const TissueMotion& motion);
// Throws base::FormatError naming the file and the field.
TissueMotion ReadTissueMotion(const std::filesystem::path& json_path);
// ground_truth/tissue_motion.json when the case has it, else no motion.
TissueMotion ReadCaseTissueMotion(const std::filesystem::path& ground_truth_dir);

}  // namespace resectar::io
