// Synthetic cases with ground truth (issue "phantoms"): the digital equivalent of the core
// paper's ex-vivo kidneys with pseudo-tumours (§3.1). A pre-operative organ with sub-surface
// tumours; an intra-operative state deformed by a smooth analytic field (bending, compression,
// a local indentation — not the StVK model, so registration is not tested against its own
// prior); a textured scene lit from the scope; exploration and live videos through a
// calibrated, mildly distorted laparoscope; ports; and the truth in ground_truth/.
#pragma once

#include <cstdint>
#include <filesystem>

#include "core/io/calibration.h"
#include "core/io/tissue_motion.h"
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/progress.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::phantom {

struct PhantomOptions {
  std::uint32_t seed = 1;
  std::string organ = "kidney";  // "kidney", "uterus", or a closed surface file [mm]
  int num_tumours = 2;           // 1 .. 4
  double tumour_min_diameter_mm = 4.0;
  double tumour_max_diameter_mm = 10.0;
  double tumour_min_depth_mm = 2.0;    // sub-surface depth of the tumour's top [mm]
  double tumour_max_depth_mm = 20.0;
  bool lobulated = false;          // bumpy tumours instead of round ones
  // Magnitude of the intra-operative deformation: 0 = rigid, 1 = default (≈ 13 % largest surface
  // strain, tumours 3-7 mm off any rigid fit), 1.25 = strongest (≈ 16 %).
  double deformation = 1.0;
  // How the intra-operative state is made (issue 11): an analytic field (bending, compression, a
  // dent over each tumour; `deformation` scales it) or a hyperelastic simulation by CalculiX
  // (gravity, the tray's support, tool pushes; fem_truth.h).
  enum class DeformationModel { kAnalytic, kFem };
  DeformationModel deformation_model = DeformationModel::kFem;
  int tools = 1;                  // fem: tool pushes (0 .. 2)
  double fem_element_mm = 5.0;    // fem: element size
  double young_min_kpa = 5.0, young_max_kpa = 15.0;  // fem: the organ's Young's modulus range
  double exploration_s = 24.0;     // exploration video length [s]
  double live_s = 20.0;            // live video length [s]
  double fps = 15.0;               // frame rate of both videos
  int width = 1280, height = 720;  // [px]
  double fov_deg = 70.0;           // horizontal field of view
  double noise_sigma = 2.0;        // sensor noise [grey levels, 0-255]
  double occlusion = 1.0;          // amount of tool occlusion in the live video (0 = none)
  bool label_volume = false;       // also write preop/labels.nii.gz
  bool stereo = false;             // add a right camera and right-eye videos
  double stereo_baseline_mm = 5.0;  // [mm]
  // Periodic tissue motion in the live video (issue 19 item 4; io/tissue_motion.h): none, a
  // heartbeat (seed 001's calf-heart trajectory, a local beating region) or breathing (the organ
  // sliding and lifting). Amplitude and rate 0: the kind's defaults (10.4 mm at 1.2 Hz; 8 mm at
  // 0.25 Hz). The truth: ground_truth/tissue_motion.json.
  io::TissueMotion::Kind motion = io::TissueMotion::Kind::kNone;
  double motion_amplitude_mm = 0.0;
  double motion_rate_hz = 0.0;
  // Also write the left eye's true depth per live frame: ground_truth/depth/live_NNNNNN.png,
  // 16-bit, z in the left camera in units of 0.01 mm per raw pixel (0: none, or beyond 655 mm).
  bool depth_maps = false;
  // Also write a safety area's true mask per live frame: ground_truth/safety_area/live_NNNNNN.png
  // (8-bit, 255 inside), the 8 mm tissue patch where live frame 0's optical axis meets the organ,
  // moving with the tissue, instruments over it left out, empty in the blackout.
  bool area_masks = false;
  // A coloured lesion (issue 18 item 6, seed 002 §4.3): a blue dye mark of this radius on the
  // organ's surface where the middle exploration frame's optical axis meets it, moving with the
  // tissue; its true centre in ground_truth/truth.json "lesion". 0: none.
  double lesion_radius_mm = 0.0;
  // Texture contrast of the surroundings (tray, fat, neighbouring tissue), 0 = featureless:
  // sets the share of reconstructed and tracked points that lie off the organ.
  double background_detail = 1.0;
  // Only the small files (case.json, preop/, calibration/, ports.json, phantom.json), not the
  // videos and ground truth: how the bundled sample case is committed (`demo` regenerates the
  // rest from phantom.json).
  bool preop_only = false;
  // Also render this many calibration captures into calibration_captures/ (issue 18;
  // calibration_captures.h): chessboard and dot-grid views, tracker poses, the true hand-eye.
  int calibration_captures = 0;
  // Not an option (not in phantom.json): a solved FEM truth (a case's phantom_fem.json) to use
  // instead of running CalculiX again. It must have been solved for these very options.
  std::filesystem::path fem_solution;
  // The flags of `phantom`.
  void Declare(base::OptionSet& set);
  bool Check() const;
  // phantom.json: every option that changes the case's bytes (preop_only excluded).
  nlohmann::json ToJson() const;
  // Throws base::FormatError naming `source` and the field.
  static PhantomOptions FromJson(const nlohmann::json& j, const std::string& source);
};

struct PhantomResult {
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> outputs;  // case-relative
};

// Writes a complete case into `out` (created, or existing and empty). Same options, same
// bytes: no absolute paths, times or host names in any file. A FEM phantom also gets
// phantom_fem.json, its solved truth (the displacements at the pre-operative vertices), from
// which the case can be regenerated without solving again. Throws base::Error.
PhantomResult GeneratePhantom(const std::filesystem::path& out, const PhantomOptions& options,
                              const base::Progress& progress = base::Progress());

// For a case written with `preop_only` (the bundled sample): regenerates its missing videos
// and ground truth from its phantom.json, after checking that the case's own files are those
// phantom.json gives (so that the regenerated truth belongs to them). A FEM phantom's truth comes
// from the case's phantom_fem.json when it has one (checked against phantom.json; the sample's
// is committed), and is solved otherwise (and added). Returns the case-relative
// paths added; none when nothing is missing or the case has no phantom.json. Throws
// base::InputError when the case's files differ from phantom.json's, base::Error otherwise.
// The calibration the phantom's laparoscope has (the case's calibration/camera.yml).
io::Calibration PhantomCalibration(const PhantomOptions& options);

std::vector<std::string> RestorePhantomCase(const std::filesystem::path& case_dir,
                                            const base::Progress& progress = base::Progress());

}  // namespace resectar::phantom
