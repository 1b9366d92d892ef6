// `annotate --simulate`: the operator's input for a phantom's keyframes, made from its ground
// truth with a person's imprecision (DESIGN.md §3, core paper §2.3 "Initialisation" and
// "contour fragments"): rough strokes along the visible organ silhouette in a few keyframes
// (a few px off, with gaps where the silhouette is cut by the image border or the scope's
// field stop, and where the person simply did not draw), ≥ 4 model ↔ image correspondences in
// the reference keyframe (a few px and mm off), and a rough crop lasso around the organ with
// some surroundings. Pixels are those of the undistorted keyframe image (same camera matrix).
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/io/annotations.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::phantom {

struct SimulateAnnotationOptions {
  std::uint32_t seed = 1;
  std::vector<int> keyframes;       // frames to choose from; empty: keyframes/keyframes.json
  int contour_keyframes = 4;        // keyframes that get strokes
  double stroke_offset_px = 3.0;    // how far strokes stray from the true silhouette [px]
  double stroke_gap_fraction = 0.3; // share of the visible silhouette not drawn
  int init_pairs = 6;               // model ↔ image correspondences
  double init_pixel_noise_px = 2.0; // [px], per axis
  double init_model_noise_mm = 1.5; // [mm], per axis
  double lasso_margin_px = 40.0;    // how much surroundings the lasso keeps [px]
  // The simulated operator's flags of `annotate --simulate`.
  void Declare(base::OptionSet& set);
  bool Check() const;
};

struct SimulatedAnnotations {
  io::ContourAnnotations contours;
  io::InitAnnotations init;
  io::CropAnnotations crop;
  nlohmann::json metrics = nlohmann::json::object();
};

// Reads the case's calibration, ports.json (its frame is the reference keyframe when it is one
// of the keyframes) and ground_truth/. Throws base::InputError when the case has no ground
// truth or no keyframes are given, base::IoError / FormatError for unreadable files.
SimulatedAnnotations SimulateAnnotations(const std::filesystem::path& case_dir,
                                         const SimulateAnnotationOptions& options);

}  // namespace resectar::phantom
