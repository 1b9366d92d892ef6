// The case stages over the core algorithms: each is its options check, the core call and the
// lines a person reads; RunStage (stage.cc) does the rest.
#include <sstream>

#include "core/base/error.h"
#include "core/base/log.h"
#include "core/base/report.h"
#include "core/base/staged_dir.h"
#include "core/pipeline/stages.h"
#include "core/eval/safety_truth.h"
#include "core/io/calibration.h"
#include "core/io/mesh_io.h"
#include "core/io/pose_csv.h"
#include "core/io/tissue_motion.h"

namespace resectar::pipeline {

namespace {

std::string Num(const nlohmann::json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }
// A report field for a summary line, "-" when the report has none: operator[] on a const json
// with a missing key is undefined behaviour (it crashed `reconstruct --poses direct`, whose
// report has no SfM reprojection error, in 2 of 4 runs).
std::string Num(const nlohmann::json& m, const char* key) {
  const auto it = m.find(key);
  return it == m.end() ? "-" : Num(*it);
}

template <typename R>
StageOutcome FromResult(const R& r) {
  StageOutcome out;
  out.ok = r.ok;
  out.message = r.message;
  out.metrics = r.metrics;
  out.inputs = r.inputs;
  out.outputs = r.outputs;
  out.warnings = r.warnings;
  return out;
}

void LogLineDebug(const std::string& line) { base::LogDebug() << line; }

}  // namespace

StageResult RunPrepare(const fs::path& case_dir, const prep::PrepareOptions& options, const ProgressCallback& progress,
                       const CancellationToken& cancel) {
  return RunDeclaredStage({"prepare", {}, {}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    std::vector<std::string> preop;
    for (const auto& [field, path] : c.manifest.ReferencedPaths()) {
      if (field.rfind("preop.", 0) == 0) preop.push_back(path);
    }
    const prep::PrepareResult r = prep::RunPrepare(c.dir, options, p);
    StageOutcome out = FromResult(r);
    out.ok = true;
    for (const auto& w : base::FindStaleInputs(c.dir, preop)) out.warnings.push_back(w);
    const auto& m = r.metrics;
    out.summary = {"nodes " + Num(m, "nodes") + ", tets " + Num(m, "tets") + ", quality min " + Num(m, "quality_min") +
                       " / median " + Num(m, "quality_median"),
                   "organ " + Num(m, "organ_volume_ml") + " ml, tumours " + Num(m, "tumour_volume_ml") + " ml, margins " +
                       Num(m, "margin_volume_ml") + " ml",
                   "model in " + (c.dir / "model").string()};
    return out;
  });
}

StageResult RunReconstruct(const fs::path& case_dir, const recon::ReconstructOptions& options,
                           const ProgressCallback& progress, const CancellationToken& cancel) {
  return RunDeclaredStage({"reconstruct", {}, {}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    const recon::ReconstructResult r = recon::RunReconstruct(c.dir, options, p, LogLineDebug);
    StageOutcome out = FromResult(r);
    // The keyframe images are many; the report keeps keyframes.json and the cloud.
    out.outputs.clear();
    for (const auto& o : r.outputs) {
      if (o.rfind("cloud/", 0) == 0 || o == "keyframes/keyframes.json") out.outputs.push_back(o);
    }
    for (const auto& w : base::FindStaleInputs(c.dir, {c.manifest.exploration_video, c.manifest.calibration})) {
      out.warnings.push_back(w);
    }
    if (r.ok) {
      const auto& m = r.metrics;
      const bool direct = m.contains("odometry_frames");
      out.summary = {"keyframes " + Num(m, "keyframes_posed") + " posed of " + Num(m, "keyframes_chosen") +
                         (direct ? ", direct odometry over " + Num(m, "odometry_frames") + " frames (" + Num(m, "odometry_lost") + " lost)"
                                 : ", reprojection error " + Num(m, "mean_reprojection_error_px") + " px") +
                         ", " + Num(m, "seconds_total") + " s",
                     "cloud " + (c.dir / "cloud" / "dense.ply").string()};
    }
    return out;
  });
}

StageResult RunLocalize(const fs::path& case_dir, const recon::LocalizeOptions& options, const ProgressCallback& progress,
                        const CancellationToken& cancel) {
  return RunDeclaredStage({"localize", {}, {"keyframes/keyframes.json"}}, options, case_dir, progress, cancel,
                          [&](const OpenedCase& c, const base::Progress& p) {
    const recon::LocalizeResult r = recon::RunLocalize(c.dir, options, p);
    StageOutcome out = FromResult(r);
    if (r.ok) {
      const auto& m = r.metrics;
      out.summary = {"seen in " + Num(m, "views_found") + " keyframes, " + Num(m, "views_used") + " used, rays " +
                         Num(m, "triangulation_angle_deg") + "° apart, reprojection " + Num(m, "reprojection_rms_px") + " px",
                     m.contains("centre_reference_mm") ? "centre " + m["centre_reference_mm"].dump() + " mm (reference frame, scale from " +
                                                             m["scale_source"].get<std::string>() + ")"
                                                       : "centre " + m["centre_world"].dump() + " (SfM units: no scale yet)",
                     "check image " + (c.dir / "lesion" / "check.png").string()};
    }
    return out;
  });
}

StageResult RunRegister(const fs::path& case_dir, const reg::CaseRegisterOptions& options, const ProgressCallback& progress,
                        const CancellationToken& cancel) {
  const StageSpec spec{
      "register", {}, {"model/model.json", "keyframes/keyframes.json", "cloud/dense.ply", "annotations/init.json"}};
  return RunDeclaredStage(spec, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    const reg::CaseRegisterResult r = reg::RunRegister(c.dir, options, p, LogLineDebug);
    StageOutcome out = FromResult(r);
    if (!r.ok) {
      out.message += " (registration/ unchanged)";
      return out;
    }
    const auto& m = r.metrics;
    out.summary = {"initialisation: PnP RMS " + Num(m, "init_reprojection_rms_px") + " px, s0 " + Num(m, "init_scale") +
                       (m.value("scale_fixed", false) ? " (fixed)" : ""),
                   "rigid baseline: median " + Num(m, "rigid_point_median_mm") + " mm, contour " +
                       Num(m, "rigid_contour_median_px") + " px",
                   Num(m, "iterations") + " iterations, " + Num(m, "seconds_optimisation") + " s",
                   "results " + (c.dir / "registration").string()};
    return out;
  });
}

StageResult RunTrack(const fs::path& case_dir, const track::TrackCaseOptions& options, const ProgressCallback& progress,
                     const CancellationToken& cancel) {
  return RunDeclaredStage({"track", {},
                       {"registration/result.json", "keyframes/keyframes.json"}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    StageOutcome out = FromResult(track::RunTrack(c.dir, options, p));
    out.summary = {"poses " + (c.dir / "tracking" / "poses.csv").string()};
    return out;
  });
}

StageResult RunRoiTrack(const fs::path& case_dir, const track::RoiCaseOptions& options, const ProgressCallback& progress,
                        const CancellationToken& cancel) {
  return RunDeclaredStage({"roi-track", {}, {}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    StageOutcome out = FromResult(track::RunRoiTrack(c.dir, options, p));
    out.summary = {"track " + (c.dir / "roi" / "track.csv").string(), "grid video and motion plot in " + (c.dir / "roi").string()};
    return out;
  });
}

namespace {

// The simulated operator's safety area on a phantom: a round tissue patch near the image centre.
track::SafetyArea SimulatedSafetyArea(const OpenedCase& c, const track::SafetyCaseOptions& options) {
  if (c.manifest.ground_truth.empty() || !fs::exists(c.dir / c.manifest.ground_truth / "organ.vtp"))
    throw base::InputError((c.dir / "case.json").string() + ": --simulate needs a phantom's ground truth (ground_truth/organ.vtp)");
  const fs::path gt = c.dir / c.manifest.ground_truth;
  const geometry::TriMesh organ = io::ReadMesh(gt / "organ.vtp").mesh;
  const std::vector<io::PoseRow> live = io::ReadPoseCsv(gt / "live_camera_from_scene.csv");
  if (options.frame >= static_cast<int>(live.size()))
    throw base::InputError("--frame " + std::to_string(options.frame) + ": the live video's truth has " +
                           std::to_string(live.size()) + " frames");
  eval::SafetyTruth truth(organ, io::ReadCalibration(c.dir / c.manifest.calibration));
  const io::TissueMotion motion = io::ReadCaseTissueMotion(gt);  // the organ as it is in that frame
  if (motion.moving()) truth.SetShape(motion.Moved(organ.V, options.frame));
  track::SafetyArea area;
  area.frame = options.frame;
  area.polygon = truth.SimulateArea(live[options.frame].camera_from_scene, options.radius_mm);
  if (area.polygon.size() < 3)
    throw base::InputError("--simulate: the organ is not in view in live frame " + std::to_string(options.frame));
  return area;
}

}  // namespace

StageResult RunSafetyVolume(const fs::path& case_dir, const track::SafetyCaseOptions& options, const ProgressCallback& progress,
                            const CancellationToken& cancel) {
  return RunDeclaredStage({"safety-volume", {}, {}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    track::SafetyCaseOptions o = options;
    track::SafetyArea area;
    if (o.simulate) {
      area = SimulatedSafetyArea(c, o);
      const fs::path tips = c.dir / c.manifest.ground_truth / "tool_tips.csv";
      if (o.tool_tips.empty() && !c.manifest.ground_truth.empty() && fs::exists(tips)) o.tool_tips = tips.string();
    } else {
      area = track::ReadSafetyArea(o.area);
    }
    StageOutcome out = FromResult(track::RunSafetyVolume(c.dir, area, o, p));
    out.summary = {"track " + (c.dir / "safety" / "track.csv").string(), "overlay video " + (c.dir / "safety" / "overlay.avi").string()};
    return out;
  });
}

StageResult RunOverlay(const fs::path& case_dir, const track::OverlayCaseOptions& options,
                       const ProgressCallback& progress, const CancellationToken& cancel) {
  return RunDeclaredStage({"overlay", {},
                       {"tracking/poses.csv", "registration/result.json"}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    StageOutcome out = FromResult(track::RunOverlay(c.dir, options, p));
    out.summary = {"overlay in " + (c.dir / "overlay").string()};
    return out;
  });
}

fs::path SessionCase(const fs::path& session) {
  fs::path p = fs::absolute(session).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  return p.parent_path().parent_path();
}

StageResult RunReplay(const track::ReplayOptions& options, const ProgressCallback& progress, const CancellationToken& cancel) {
  // The session is read before the case: a wrong --session is named as such, and nothing is
  // written (the report goes into the case only once the replay succeeded).
  StageSpec spec{"replay", {}, {}};
  spec.needs_case = false;
  return RunDeclaredStage(spec, options, SessionCase(options.session), progress, cancel,
                          [&](const OpenedCase& c, const base::Progress& p) {
                            StageOutcome out = FromResult(track::RunReplay(options, p));
                            const fs::path out_dir = options.out.empty() ? fs::absolute(options.session) / "replay" : fs::absolute(options.out);
                            out.summary = {"replay in " + out_dir.lexically_normal().string()};
                            (void)c;
                            return out;
                          });
}

StageResult RunEvaluate(const fs::path& case_dir, const eval::EvaluateOptions& options,
                        const ProgressCallback& progress, const CancellationToken& cancel) {
  return RunDeclaredStage({"evaluate", {}, {}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    const eval::EvaluateResult r = eval::RunEvaluate(c.dir, options, p);
    StageOutcome out;
    out.ok = r.ok;
    out.message = r.message;
    out.metrics = r.metrics;
    out.inputs = r.inputs;
    for (const auto& problem : r.problems) out.warnings.push_back(problem);
    out.summary = {r.metrics.dump(2)};
    return out;
  });
}

StageResult RunPhantom(const fs::path& out_dir, const phantom::PhantomOptions& options, const ProgressCallback& progress,
                       const CancellationToken& cancel) {
  StageSpec spec{"phantom", {}, {}};
  spec.needs_case = false;
  return RunDeclaredStage(spec, options, out_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    if (out_dir.empty()) throw base::InputError("phantom: no folder given for the new case (--out DIR)");
    for (const auto& line : base::RecoverInterruptedCommits(c.dir.parent_path(), c.dir.filename().string())) {
      base::LogWarning() << line;
    }
    const phantom::PhantomResult r = phantom::GeneratePhantom(c.dir, options, p);
    StageOutcome out;
    out.metrics = r.metrics;
    out.outputs = r.outputs;
    out.message = "phantom case with " + Num(r.metrics, "tumours") + " tumour(s)";
    std::string what = options.preop_only ? std::string("pre-operative files only, ")
                                          : Num(r.metrics, "exploration_frames") + " exploration and " +
                                                Num(r.metrics, "live_frames") + " live frames" +
                                                (options.stereo ? " per eye, " : ", ");
    out.summary = {c.dir.string() + " (" + what + Num(r.metrics, "tumours") + " tumours, max strain " +
                   Num(r.metrics, "max_edge_strain") + ")"};
    return out;
  });
}

}  // namespace resectar::pipeline
