#include "core/pipeline/readiness.h"

#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/report.h"
#include "core/base/sha256.h"
#include "core/io/calibration.h"
#include "core/io/video.h"
#include "core/io/case_manifest.h"
#include "core/pipeline/stage.h"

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
  if (stage == "ports") return "";   // measured ports need nothing; shafts say what they lack
  if (stage == "replay") return "";  // the page says when there is no session yet
  if (stage == "register") {
    if (!model) return "no model: run Prepare";
    if (!keyframes || !cloud) return "no reconstruction: run Reconstruct";
    if (!has("annotations/init.json")) return "no initialisation pairs (annotations/init.json): Annotate";
    return "";
  }
  if (stage == "track" || stage == "live") {
    if (!registration) return "no registration: run Register";
    if (stage == "track" && !has(m.live_video)) return "no live video (case.json video.live)";
    if (stage == "live" && !RegistrationAccepted(case_dir))
      return "the registration is not accepted: review it and Accept it in the Register step";
    return "";
  }
  if (stage == "overlay") return has("tracking/poses.csv") ? "" : "no tracked poses: run track";
  if (stage == "roi-track" || stage == "safety-volume") {
    if (!has(m.live_video)) return "no stereo live video (case.json video.live and video.live_right)";
    if (!has(m.calibration)) return "no camera calibration (case.json calibration)";
    try {
      const io::Calibration cal = io::ReadCalibration(case_dir / m.calibration);
      if (!cal.is_stereo()) return stage == "roi-track" ? "a mono calibration: ROI tracking needs a stereo one"
                                                        : "a mono calibration: the safety volume needs a stereo one";
      if (!has(m.live_video_right)) {
        // One side-by-side video (twice the calibration's width) holds both eyes.
        const io::VideoInfo info = io::VideoReader::OpenFile(case_dir / m.live_video).info();
        if (info.width != 2 * cal.left.width || info.height != cal.left.height)
          return "no stereo live video (case.json video.live_right, or a side-by-side video.live)";
      }
    } catch (const base::Error& e) {
      return std::string("the calibration or the live video cannot be read: ") + e.what();
    }
    return "";
  }
  if (stage == "evaluate") return m.ground_truth.empty() ? "the case has no ground truth (phantoms only)" : "";
  return "unknown stage '" + stage + "'";
}

std::vector<StageState> StageStates(const fs::path& case_dir) {
  std::vector<StageState> out;
  for (const char* stage : {"prepare", "reconstruct", "annotate", "ports", "register", "track", "overlay", "evaluate"}) {
    StageState s;
    s.stage = stage;
    std::error_code ec;
    if (fs::exists(case_dir / "reports" / (std::string(stage) + ".json"), ec)) {
      try {
        const base::Report r = base::ReadReport(case_dir, stage);
        s.has_report = true;
        s.status = r.status;
        s.message = r.message;
        s.warnings = r.warnings;
        s.elapsed_s = r.elapsed_s;
        for (const auto& in : r.inputs) {
          if (in.sha256.empty()) continue;  // not a file (camera:N)
          const fs::path f = case_dir / in.path;
          if (!fs::is_regular_file(f, ec) || base::Sha256File(f) != in.sha256) s.changed_inputs.push_back(in.path);
        }
      } catch (const std::exception& e) {
        s.error = e.what();
      }
    }
    out.push_back(std::move(s));
  }
  return out;
}

namespace {
fs::path AcceptedFile(const fs::path& case_dir) { return case_dir / "registration" / "accepted.json"; }
}  // namespace

void AcceptRegistration(const fs::path& case_dir) {
  const fs::path result = case_dir / "registration" / "result.json";
  if (!fs::exists(result)) throw base::InputError(result.string() + ": no registration to accept: run Register first");
  const nlohmann::json j = {{"result_sha256", base::Sha256File(result)},
                            {"accepted_utc", UtcStamp("%Y-%m-%dT%H:%M:%SZ")}};
  base::WriteFileAtomic(AcceptedFile(case_dir), j.dump(1) + "\n");
}

bool RegistrationAccepted(const fs::path& case_dir) {
  const fs::path result = case_dir / "registration" / "result.json", accepted = AcceptedFile(case_dir);
  std::error_code ec;
  if (!fs::exists(result, ec) || !fs::exists(accepted, ec)) return false;
  try {
    const nlohmann::json j = nlohmann::json::parse(base::ReadFileBytes(accepted));
    return j.value("result_sha256", std::string()) == base::Sha256File(result);
  } catch (const std::exception&) {
    return false;  // a malformed acceptance is no acceptance
  }
}

}  // namespace resectar::pipeline
