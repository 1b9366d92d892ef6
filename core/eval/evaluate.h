// `evaluate`: compares a case's results with its ground_truth/ (DESIGN.md §3, §6). Errors a
// surgeon would see are measured in camera frames, never after fitting the result to the
// truth. This version checks the phantom's own consistency (truth poses against its videos,
// tumours inside the organ, closed truth surfaces), the reconstruction, the registration, and
// tracking with the overlay's rings.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/options.h"
#include "core/base/progress.h"

namespace resectar::base {
class OptionSet;
}

namespace resectar::eval {

struct EvaluateOptions {
  int frames_per_video = 6;  // frames checked against the truth poses per video
  int cut_frame_stride = 5;  // the cut-along-the-ray metric on every Nth confidently tracked frame
  // A truth pose fails its video frame when the organ's outline rendered under it lies farther
  // than this (median) from the red organ's edge in the frame [px].
  double max_outline_px = 8.0;
  // The flags of `evaluate`.
  void Declare(base::OptionSet& set);
  bool Check() const {
    RESECTAR_CHECK_OPTION_MSG(frames_per_video >= 1, "--frames: must be ≥ 1");
    RESECTAR_CHECK_OPTION_MSG(cut_frame_stride >= 1, "--cut-stride: must be ≥ 1");
    return true;
  }
};

struct EvaluateResult {
  bool ok = false;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs;
  std::vector<std::string> problems;  // consistency failures, one line each
};

// Throws base::Error when the case or its ground truth cannot be read.
EvaluateResult RunEvaluate(const std::filesystem::path& case_dir, const EvaluateOptions& options,
                           const base::Progress& progress = base::Progress());

}  // namespace resectar::eval
