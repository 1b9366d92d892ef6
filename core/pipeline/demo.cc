// The `demo` stage: the whole pipeline on a copy of a case (the bundled sample by default). It
// never writes into the source case or into sample_cases/. Paths are made absolute once, here,
// so a relative --out is never resolved twice.
#include <iterator>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/report.h"
#include "core/base/staged_dir.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/phantom/phantom.h"
#include "core/pipeline/readiness.h"
#include "core/pipeline/stages.h"

#ifndef RESECTAR_SAMPLE_CASES_DIR
#define RESECTAR_SAMPLE_CASES_DIR ""
#endif

namespace resectar::pipeline {

void DemoOptions::Declare(base::OptionSet& set) {
  set.Path("case", case_dir, "source case folder (default: the bundled sample)");
  set.Path("out", out, "folder for the working copy and results");
  set.Flag("force", force, "replace a previous demo output in --out");
}

bool DemoOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!out.empty(), "--out: must name a folder");
  return true;
}

fs::path DefaultSampleCase() {
  // The source tree's sample (a build run from its tree), else next to the executable.
  const fs::path compiled = fs::path(RESECTAR_SAMPLE_CASES_DIR) / "kidney";
  if (io::IsCaseFolder(compiled)) return compiled;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  for (fs::path dir = exe.parent_path(); !dir.empty() && dir != dir.root_path(); dir = dir.parent_path()) {
    if (io::IsCaseFolder(dir / "sample_cases" / "kidney")) return dir / "sample_cases" / "kidney";
  }
  throw base::IoError(compiled.string(), "the bundled sample case is not found; pass --case DIR");
}

namespace {

void PrepareWorkingCopy(const fs::path& source, const fs::path& out, bool force) {
  if (base::IsInside(out, source) || base::IsInside(source, out)) {
    throw base::InputError("--out " + out.string() + " overlaps the source case " + source.string() +
                           "; the demo works on a separate copy");
  }
  const fs::path samples = fs::path(RESECTAR_SAMPLE_CASES_DIR);
  if (!samples.empty() && base::IsInside(out, samples)) {
    throw base::InputError("--out " + out.string() + " is inside sample_cases/, which the demo never writes to");
  }
  std::error_code ec;
  if (fs::is_directory(out, ec)) {
    // A demo killed while it regenerated the phantom leaves only its staging folder behind
    // (`..phantom-regenerate.staging-<pid>-…`): swept first, so that the folder counts as empty.
    for (const auto& line : base::RecoverInterruptedCommits(out)) base::LogInfo() << line;
  }
  if (fs::exists(out, ec)) {
    const bool empty = fs::is_directory(out, ec) && fs::is_empty(out, ec);
    const bool previous_demo = fs::exists(out / "reports" / "demo.json", ec);
    if (!empty && !(force && previous_demo)) {
      throw base::InputError("--out " + out.string() + " exists and is not empty" +
                             (previous_demo ? " (a previous demo: add --force to replace it)"
                                            : " and is not a previous demo output; choose another folder"));
    }
  }
  fs::create_directories(out.parent_path(), ec);
  // Copy into a staging sibling and swap it in: a failed copy leaves the earlier demo as it was.
  base::ResultTransaction tx("demo");
  const fs::path tmp = tx.Stage(out);
  fs::copy(source, tmp, fs::copy_options::recursive, ec);
  if (ec) throw base::IoError(source.string(), "cannot copy the case to " + out.string() + ": " + ec.message());
  // The copy starts clean: no logs or reports of the source, only a demo report that says the
  // demo has not finished — so a demo killed half-way is still a demo output --force replaces.
  fs::remove_all(tmp / "logs", ec);
  fs::remove_all(tmp / "reports", ec);
  base::Report unfinished;
  unfinished.command = "demo";
  unfinished.status = "failed";
  unfinished.message = "the demo did not finish (interrupted)";
  base::WriteReport(tmp, unfinished);
  tx.Commit();
}

// What the demo runs, in order (DESIGN.md §3).
enum class Step { kInfo, kPrepare, kReconstruct, kAnnotate, kRegister, kTrack, kOverlay, kEvaluate };
constexpr const char* kStepNames[] = {"info", "prepare", "reconstruct", "annotate", "register", "track", "overlay", "evaluate"};

// Why a step cannot run on this case ("" when it can). Simulating annotations needs the truth.
std::string MissingInput(Step step, const fs::path& out) {
  if (step == Step::kInfo) return "";
  const std::string missing = MissingInputs(kStepNames[static_cast<int>(step)], out);
  if (!missing.empty() || step != Step::kAnnotate) return missing;
  return io::LoadCase(out).ground_truth.empty() ? "simulating annotations needs ground truth" : "";
}

// The figures of each stage the demo report repeats.
void CopyMetrics(Step step, const StageResult& r, nlohmann::json& metrics) {
  auto copy = [&](const std::string& prefix, std::initializer_list<const char*> keys) {
    for (const char* k : keys) {
      if (r.metrics.contains(k)) metrics[prefix + k] = r.metrics[k];
    }
  };
  switch (step) {
    case Step::kPrepare: copy("prepare_", {"tets", "nodes"}); break;
    case Step::kReconstruct: copy("reconstruct_", {"keyframes_posed", "dense_points"}); break;
    case Step::kAnnotate: copy("annotate_", {"init_pairs"}); break;
    case Step::kRegister: copy("register_", {"point_median_mm", "contour_median_px", "scale"}); break;
    case Step::kTrack:
      copy("track_", {"fps", "latency_ms_p50", "latency_ms_p99", "realtime_factor", "confident_fraction"});
      break;
    case Step::kOverlay: copy("overlay_", {"frames_with_overlay"}); break;
    case Step::kEvaluate:
      copy("evaluate_", {"tumour_tre_mm", "rigid_tumour_tre_mm", "surface_error_mm", "tracking_success_rate",
                         "tracking_confident_hidden_rate", "tracking_confident_wrong_rate", "tracking_pose_wrong_rate",
                         "ring_error_mm", "ring_error_px"});
      break;
    default: break;
  }
}

StageResult RunStep(Step step, const fs::path& out, const ProgressCallback& progress, const CancellationToken& cancel) {
  switch (step) {
    case Step::kPrepare: return RunPrepare(out, {}, progress, cancel);
    case Step::kReconstruct: return RunReconstruct(out, {}, progress, cancel);
    case Step::kAnnotate: {
      AnnotateOptions o;
      o.simulate = true;
      o.force = true;  // the copy's annotations are the demo's own
      return RunAnnotate(out, o, progress, cancel);
    }
    case Step::kRegister: return RunRegister(out, {}, progress, cancel);
    case Step::kTrack: return RunTrack(out, {}, progress, cancel);
    case Step::kOverlay: {
      track::OverlayCaseOptions o;
      o.every = 30;  // a PNG frame every 2 s of the sample's live video, besides the video
      return RunOverlay(out, o, progress, cancel);
    }
    case Step::kEvaluate: return RunEvaluate(out, {}, progress, cancel);
    default: return {};
  }
}

}  // namespace

StageResult RunDemo(const DemoOptions& options, const ProgressCallback& progress, const CancellationToken& cancel,
                    const std::function<void(const StageResult&)>& on_stage) {
  StageSpec spec{"demo", {}, {}};
  spec.needs_case = false;
  const fs::path out = fs::absolute(options.out.empty() ? fs::path("resectar-demo") : fs::path(options.out)).lexically_normal();
  return RunDeclaredStage(spec, options, out, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    const fs::path source = options.case_dir.empty() ? DefaultSampleCase() : fs::absolute(options.case_dir);
    io::LoadCase(source);  // fail early, before copying, if it is not a valid case
    p.Report(0.0, "copying the case");
    PrepareWorkingCopy(source, c.dir, options.force);
    base::LogInfo() << "demo: working on a copy of " << source.string() << " in " << c.dir.string();
    // The bundled sample is committed without its videos and ground truth: regenerate them on
    // the copy (deterministic, about a minute and a half for the default phantom).
    const std::vector<std::string> restored = phantom::RestorePhantomCase(c.dir, p.Sub(0.0, 0.4));
    if (!restored.empty()) base::LogInfo() << "demo: regenerated " << restored.size() << " file(s) from phantom.json";
    const base::Progress rest = p.Sub(restored.empty() ? 0.0 : 0.4, 1.0);

    StageOutcome outcome;
    outcome.inputs.push_back((c.dir / "case.json").string());
    std::vector<std::string> ran, skipped;
    const int total = static_cast<int>(std::size(kStepNames));
    for (int i = 0; i < total; ++i) {
      const Step step = static_cast<Step>(i);
      const std::string name = kStepNames[i];
      const base::Progress sp = rest.Sub(static_cast<double>(i) / total, static_cast<double>(i + 1) / total);
      sp.ThrowIfCancelled();
      if (step == Step::kInfo) {
        const io::Description d = io::Describe(c.dir);
        outcome.summary.push_back(d.ToText());
        outcome.metrics["case_files_missing_or_invalid"] = static_cast<int>(d.errors.size());
        outcome.metrics["case_warnings"] = static_cast<int>(d.warnings.size());
        ran.push_back(name);
        if (!d.ok()) {
          outcome.ok = false;
          outcome.message = "the case has missing or invalid files: " + d.errors.front();
          break;
        }
        continue;
      }
      const std::string missing = MissingInput(step, c.dir);
      if (!missing.empty()) {
        sp.Report(1.0, "skipped " + name + ": " + missing);
        base::LogInfo() << "demo: skipped " << name << ": " << missing;
        skipped.push_back(name);
        continue;
      }
      sp.Report(0.0, name);
      const StageResult r = RunStep(step, c.dir, [sp](double f, const std::string& m) { sp.Report(f, m); }, cancel);
      if (on_stage) on_stage(r);
      if (r.status == StageStatus::kCancelled) throw base::CancelledError();
      ran.push_back(name);
      CopyMetrics(step, r, outcome.metrics);
      outcome.metrics[name + "_elapsed_s"] = r.elapsed_s;
      if (!r.ok()) {
        outcome.ok = false;
        outcome.message = name + " failed: " + r.message;
        break;
      }
    }
    p.Report(1.0, "done");
    auto join = [](const std::vector<std::string>& v) {
      std::string s;
      for (const auto& n : v) s += (s.empty() ? "" : ", ") + n;
      return s;
    };
    outcome.metrics["stages_run"] = static_cast<int>(ran.size());
    outcome.metrics["stages_skipped"] = static_cast<int>(skipped.size());
    outcome.metrics["regenerated_files"] = static_cast<int>(restored.size());
    if (outcome.ok) outcome.message = "ran " + std::to_string(ran.size()) + " stage(s)";
    outcome.summary.push_back("Stages run: " + join(ran) + ".");
    if (!skipped.empty()) outcome.summary.push_back("Skipped (the case lacks their inputs): " + join(skipped) + ".");
    if (fs::exists(c.dir / "overlay" / "overlay.avi")) {
      outcome.summary.push_back("Overlay video: " + (c.dir / "overlay" / "overlay.avi").string());
    }
    outcome.summary.push_back("Results in " + c.dir.string());
    return outcome;
  });
}

}  // namespace resectar::pipeline
