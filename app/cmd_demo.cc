// `resectar demo [--case DIR] [--out DIR]`: the whole pipeline on a copy of a case (the bundled
// sample by default). It never writes into the source case or into sample_cases/. Stages that
// are not built yet are named as such, never simulated.
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/io/annotations.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/phantom/annotate_sim.h"
#include "core/phantom/phantom.h"

#ifndef RESECTAR_SAMPLE_CASES_DIR
#define RESECTAR_SAMPLE_CASES_DIR ""
#endif

namespace resectar::app {

namespace {

// The pipeline in order (DESIGN.md §3); `built` marks those this version can run.
struct Stage {
  const char* name;
  bool built;
};
constexpr Stage kPipeline[] = {{"info", true},      {"prepare", true},   {"reconstruct", true},
                               {"annotate", true}, {"register", true}, {"track", true},
                               {"overlay", true},   {"evaluate", true}};

struct DemoOptions {
  std::string case_dir;             // source case; empty: the bundled sample
  std::string out = "resectar-demo";  // working copy (created; must be empty or a previous demo)
  bool force = false;               // replace a previous demo output in `out`
  bool Check() const {
    RESECTAR_CHECK_OPTION(!out.empty());
    return true;
  }
};

fs::path DefaultSampleCase() {
  // The source tree's sample (a build run from its tree), else next to the executable.
  const fs::path compiled = fs::path(RESECTAR_SAMPLE_CASES_DIR) / "kidney";
  if (io::IsCaseFolder(compiled)) return compiled;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  for (fs::path dir = exe.parent_path(); !dir.empty() && dir != dir.root_path();
       dir = dir.parent_path()) {
    if (io::IsCaseFolder(dir / "sample_cases" / "kidney")) return dir / "sample_cases" / "kidney";
  }
  throw base::IoError(compiled.string(), "the bundled sample case is not found; pass --case DIR");
}

void PrepareWorkingCopy(const fs::path& source, const fs::path& out, bool force) {
  if (base::IsInside(out, source) || base::IsInside(source, out)) {
    throw base::InputError("--out " + out.string() + " overlaps the source case " +
                           source.string() + "; the demo works on a separate copy");
  }
  const fs::path samples = fs::path(RESECTAR_SAMPLE_CASES_DIR);
  if (!samples.empty() && base::IsInside(out, samples)) {
    throw base::InputError("--out " + out.string() + " is inside sample_cases/, which the demo "
                           "never writes to");
  }
  std::error_code ec;
  if (fs::exists(out, ec)) {
    const bool empty = fs::is_directory(out, ec) && fs::is_empty(out, ec);
    const bool previous_demo = fs::exists(out / "reports" / "demo.json", ec);
    if (!empty && !(force && previous_demo)) {
      throw base::InputError(
          "--out " + out.string() + " exists and is not empty" +
          (previous_demo ? " (a previous demo: add --force to replace it)"
                         : " and is not a previous demo output; choose another folder"));
    }
    fs::remove_all(out, ec);
    if (ec) throw base::IoError(out.string(), "cannot remove the previous demo: " + ec.message());
  }
  fs::create_directories(out.parent_path().empty() ? fs::path(".") : out.parent_path(), ec);
  // Copy into a temporary sibling, then rename, so that a failed copy leaves nothing half-done.
  const fs::path tmp = out.string() + ".partial";
  fs::remove_all(tmp, ec);
  fs::copy(source, tmp, fs::copy_options::recursive, ec);
  if (ec) {
    fs::remove_all(tmp, ec);
    throw base::IoError(source.string(), "cannot copy the case to " + out.string());
  }
  // The copy starts clean: no logs or reports of the source.
  fs::remove_all(tmp / "logs", ec);
  fs::remove_all(tmp / "reports", ec);
  fs::rename(tmp, out, ec);
  if (ec) throw base::IoError(out.string(), "cannot create: " + ec.message());
}

int RunDemo(const DemoOptions& options, const CLI::App& sub, CommandContext& context) {
  base::CheckOptions(options, "demo");
  const fs::path source = options.case_dir.empty() ? DefaultSampleCase() : fs::path(options.case_dir);
  io::LoadCase(source);  // fail early, before copying, if it is not a valid case
  const fs::path out = options.out;
  base::Progress progress = context.progress();
  progress.Report(0.0, "copying the case");
  PrepareWorkingCopy(source, out, options.force);
  const fs::path log = context.AttachCaseLog(out);
  base::LogInfo() << "demo: working on a copy of " << source.string() << " in " << out.string();
  // The bundled sample is committed without its videos and ground truth: regenerate them on the
  // copy (deterministic, about a minute and a half for the default phantom).
  const std::vector<std::string> restored =
      phantom::RestorePhantomCase(out, progress.Sub(0.0, 0.6));
  if (!restored.empty()) {
    base::LogInfo() << "demo: regenerated " << restored.size() << " file(s) from phantom.json";
  }
  progress = progress.Sub(restored.empty() ? 0.0 : 0.6, 1.0);

  base::Report report;
  report.options = EffectiveOptions(sub);
  report.inputs.push_back(base::RecordFile(out, out / "case.json"));
  nlohmann::json ran = nlohmann::json::array(), not_built = nlohmann::json::array();
  nlohmann::json skipped = nlohmann::json::array();  // built, but the case lacks their inputs
  const int total = static_cast<int>(std::size(kPipeline));
  int done = 0;
  bool ok = true;
  for (const Stage& stage : kPipeline) {
    const base::Progress step =
        progress.Sub(static_cast<double>(done) / total, static_cast<double>(done + 1) / total);
    ++done;
    if (!stage.built) {
      step.Report(1.0, std::string("skipped ") + stage.name + ": not built yet");
      not_built.push_back(stage.name);
      continue;
    }
    step.Report(0.0, stage.name);
    const std::string name = stage.name;
    if (name == "info") {
      const io::Description d = io::Describe(out);
      context.console().Finish();
      std::cout << d.ToText();
      if (!d.ok()) ok = false;
      report.metrics["case_files_missing_or_invalid"] = static_cast<int>(d.errors.size());
      report.metrics["case_warnings"] = static_cast<int>(d.warnings.size());
    } else if (name == "prepare") {
      if (!ok) break;  // a case with missing files cannot be prepared
      const prep::PrepareOptions defaults;
      RunPrepareStage(out, defaults, {{"case", out.string()}, {"mesher", defaults.mesher},
                                      {"spacing", defaults.spacing_mm}}, context);
      const base::Report prepared = base::ReadReport(out, "prepare");
      report.metrics["prepare_tets"] = prepared.metrics["tets"];
      report.metrics["prepare_nodes"] = prepared.metrics["nodes"];
    } else if (name == "reconstruct") {
      const io::CaseManifest cm = io::LoadCase(out);
      if (cm.exploration_video.empty()) {
        step.Report(1.0, "skipped reconstruct: the case has no exploration video");
        skipped.push_back(stage.name);
        continue;
      }
      const recon::ReconstructOptions defaults;
      const int rc = RunReconstructStage(out, defaults, {{"case", out.string()}, {"keyframes", defaults.keyframes.intervals}},
                                         context);
      const base::Report rr = base::ReadReport(out, "reconstruct");
      if (rc != kExitOk) {
        ok = false;
        report.message = "reconstruct failed: " + rr.message;
        ran.push_back(stage.name);
        break;
      }
      report.metrics["reconstruct_keyframes_posed"] = rr.metrics["keyframes_posed"];
      report.metrics["reconstruct_dense_points"] = rr.metrics["dense_points"];
    } else if (name == "annotate") {
      // The operator's input needs the keyframes that reconstruct chooses.
      if (!fs::exists(out / "keyframes" / "keyframes.json") || io::LoadCase(out).ground_truth.empty()) {
        step.Report(1.0, "skipped annotate: it needs keyframes (reconstruct) and, to simulate, ground truth");
        skipped.push_back(stage.name);
        continue;
      }
      const phantom::SimulatedAnnotations a = phantom::SimulateAnnotations(out, {});
      const fs::path dir = out / "annotations";
      io::WriteAnnotation(dir / "contours.json", io::ToJson(a.contours));
      io::WriteAnnotation(dir / "init.json", io::ToJson(a.init));
      io::WriteAnnotation(dir / "crop.json", io::ToJson(a.crop));
      report.metrics["annotate_init_pairs"] = a.metrics["init_pairs"];
    } else if (name == "register") {
      if (!fs::exists(out / "annotations" / "init.json") || !fs::exists(out / "cloud" / "dense.ply")) {
        step.Report(1.0, "skipped register: it needs a reconstruction and annotations");
        skipped.push_back(stage.name);
        continue;
      }
      const reg::CaseRegisterOptions defaults;
      const int rc = RunRegisterStage(out, defaults, {{"case", out.string()}, {"terms", defaults.solver.terms},
                                                      {"levels", defaults.solver.levels}}, context);
      const base::Report rr = base::ReadReport(out, "register");
      ran.push_back(stage.name);
      if (rc != kExitOk) {
        ok = false;
        report.message = "register failed: " + rr.message;
        break;
      }
      report.metrics["register_point_median_mm"] = rr.metrics["point_median_mm"];
      report.metrics["register_contour_median_px"] = rr.metrics["contour_median_px"];
      report.metrics["register_scale"] = rr.metrics["scale"];
      continue;
    } else if (name == "track") {
      if (!fs::exists(out / "registration" / "result.json") || io::LoadCase(out).live_video.empty()) {
        step.Report(1.0, "skipped track: it needs a registration and a live video");
        skipped.push_back(stage.name);
        continue;
      }
      const track::TrackCaseOptions defaults;
      const int rc = RunTrackStage(out, defaults, {{"case", out.string()}}, context);
      const base::Report rr = base::ReadReport(out, "track");
      ran.push_back(stage.name);
      if (rc != kExitOk) {
        ok = false;
        report.message = "track failed: " + rr.message;
        break;
      }
      for (const char* key : {"fps", "latency_ms_p50", "latency_ms_p99", "realtime_factor", "confident_fraction"}) {
        report.metrics[std::string("track_") + key] = rr.metrics[key];
      }
      continue;
    } else if (name == "overlay") {
      if (!fs::exists(out / "tracking" / "poses.csv")) {
        step.Report(1.0, "skipped overlay: it needs tracked poses");
        skipped.push_back(stage.name);
        continue;
      }
      track::OverlayCaseOptions o;
      o.every = 30;  // a PNG frame every 2 s of the sample's live video, besides the video
      const int rc = RunOverlayStage(out, o, {{"case", out.string()}, {"every", o.every}}, context);
      const base::Report rr = base::ReadReport(out, "overlay");
      ran.push_back(stage.name);
      if (rc != kExitOk) {
        ok = false;
        report.message = "overlay failed: " + rr.message;
        break;
      }
      report.metrics["overlay_frames_with_overlay"] = rr.metrics["frames_with_overlay"];
      continue;
    } else if (name == "evaluate") {
      if (io::LoadCase(out).ground_truth.empty()) {
        step.Report(1.0, "skipped evaluate: the case has no ground truth");
        skipped.push_back(stage.name);
        continue;
      }
      const eval::EvaluateOptions defaults;
      const eval::EvaluateResult r = RunEvaluateStage(
          out, defaults, {{"case", out.string()}, {"frames", defaults.frames_per_video}}, context);
      if (!r.ok) ok = false;
      for (const char* key : {"tumour_tre_mm", "rigid_tumour_tre_mm", "surface_error_mm", "tracking_success_rate",
                              "tracking_confident_hidden_rate", "tracking_confident_wrong_rate", "tracking_pose_wrong_rate",
                              "ring_error_mm", "ring_error_px"}) {
        if (r.metrics.contains(key)) report.metrics[std::string("evaluate_") + key] = r.metrics[key];
      }
    }
    ran.push_back(stage.name);
  }
  progress.Report(1.0, "done");
  context.console().Finish();
  report.metrics["stages_run"] = static_cast<int>(ran.size());
  report.metrics["regenerated_files"] = static_cast<int>(restored.size());
  report.metrics["stages_not_built"] = static_cast<int>(not_built.size());
  report.metrics["stages_skipped"] = static_cast<int>(skipped.size());
  std::string names;
  for (const auto& n : not_built) names += (names.empty() ? "" : ", ") + n.get<std::string>();
  report.status = ok ? "ok" : "failed";
  if (ok) {
    report.message = "ran " + std::to_string(ran.size()) + " stage(s)" + (names.empty() ? "" : "; not built yet: " + names);
  } else if (report.message.empty()) {
    report.message = "the case has missing or invalid files";
  }
  const fs::path report_path = context.WriteReport(out, report);
  std::string ran_names;
  for (const auto& n : ran) ran_names += (ran_names.empty() ? "" : ", ") + n.get<std::string>();
  std::string skipped_names;
  for (const auto& n : skipped) skipped_names += (skipped_names.empty() ? "" : ", ") + n.get<std::string>();
  std::cout << "\nStages run: " << ran_names << "."
            << (skipped_names.empty() ? "" : "\nSkipped (the case lacks their inputs): " + skipped_names + ".")
            << (names.empty() ? "" : "\nNot built yet in this version: " + names + ".")
            << (fs::exists(out / "overlay" / "overlay.avi") ? "\nOverlay video: " + (out / "overlay" / "overlay.avi").string() : "")
            << "\nResults in " << out.string() << " (report " << report_path.string()
            << ", log " << log.string() << ")" << std::endl;
  if (!ok) {
    std::cerr << "resectar demo: " << report.message << std::endl;
    return kExitFailed;
  }
  return kExitOk;
}
}  // namespace

Command DemoCommand() {
  Command c;
  c.name = "demo";
  c.summary = "run the pipeline on a copy of a case (the bundled sample by default)";
  c.setup = [](CLI::App* sub) {
    auto options = std::make_shared<DemoOptions>();
    sub->add_option("--case", options->case_dir, "source case folder (default: bundled sample)");
    sub->add_option("--out", options->out, "folder for the working copy and results")
        ->capture_default_str();
    sub->add_flag("--force", options->force, "replace a previous demo output in --out");
    return [options, sub](CommandContext& context) { return RunDemo(*options, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
