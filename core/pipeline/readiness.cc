#include "core/pipeline/readiness.h"

#include "core/base/error.h"
#include "core/io/case_manifest.h"

namespace resectar::pipeline {

namespace fs = std::filesystem;

std::string MissingInputs(const std::string& stage, const fs::path& case_dir) {
  io::CaseManifest m;
  try {
    m = io::LoadCase(case_dir);
  } catch (const base::Error& e) {
    return std::string("the case cannot be read: ") + e.what();
  }
  std::error_code ec;
  auto has = [&](const std::string& rel) { return !rel.empty() && fs::exists(case_dir / rel, ec); };
  const bool model = has("model/model.json");
  const bool keyframes = has("keyframes/keyframes.json");
  const bool cloud = has("cloud/dense.ply");
  const bool registration = has("registration/result.json");
  if (stage == "prepare") {
    if (!has(m.organ) && !has(m.label_volume)) return "no pre-operative organ surface or label volume in case.json";
    return "";
  }
  if (stage == "reconstruct") {
    if (!has(m.exploration_video)) return "no exploration video (case.json video.exploration)";
    if (!has(m.calibration)) return "no camera calibration (case.json calibration)";
    return "";
  }
  if (stage == "annotate") return keyframes ? "" : "no keyframes: run Reconstruct";
  if (stage == "register") {
    if (!model) return "no model: run Prepare";
    if (!keyframes || !cloud) return "no reconstruction: run Reconstruct";
    if (!has("annotations/init.json")) return "no initialisation pairs (annotations/init.json): Annotate";
    return "";
  }
  if (stage == "track" || stage == "live") {
    if (!registration) return "no registration: run Register";
    if (stage == "track" && !has(m.live_video)) return "no live video (case.json video.live)";
    return "";
  }
  if (stage == "overlay") return has("tracking/poses.csv") ? "" : "no tracked poses: run track";
  if (stage == "evaluate") return m.ground_truth.empty() ? "the case has no ground truth (phantoms only)" : "";
  return "unknown stage '" + stage + "'";
}

}  // namespace resectar::pipeline
