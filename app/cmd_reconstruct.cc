// `resectar reconstruct --case DIR`: exploratory video -> keyframes -> COLMAP SfM -> dense cloud
// (or stereo pairs) -> keyframes/, sfm/, cloud/dense.ply (core paper §2.3).
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/io/case_manifest.h"
#include "core/recon/reconstruct.h"

namespace resectar::app {

namespace {
struct ReconstructCli {
  std::string case_dir;
  recon::ReconstructOptions options;
};
}  // namespace

int RunReconstructStage(const fs::path& case_dir, const recon::ReconstructOptions& options,
                        const nlohmann::json& effective_options, CommandContext& context) {
  base::Report report;
  report.command = "reconstruct";
  report.options = effective_options;
  return RunWithFailureReport(case_dir, report, context, [&] {
    const recon::ReconstructResult r = recon::RunReconstruct(
        case_dir, options, context.progress(), [](const std::string& line) { base::LogDebug() << line; });
    context.console().Finish();
    for (const auto& w : r.warnings) base::LogWarning() << w;
    for (const auto& in : r.inputs) report.inputs.push_back(base::RecordFile(case_dir, in));
    for (const auto& out : r.outputs) {
      if (out.rfind("cloud/", 0) == 0 || out == "keyframes/keyframes.json") report.outputs.push_back(base::RecordFile(case_dir, out));
    }
    report.metrics = r.metrics;
    report.status = r.ok ? "ok" : "failed";
    report.message = r.message;
    const fs::path path = context.WriteReport(case_dir, report);
    if (!r.ok) {
      std::cerr << "resectar reconstruct: " << r.message << std::endl;
      return kExitFailed;
    }
    std::cout << "reconstruct: " << r.message << "\n  keyframes " << r.metrics["keyframes_posed"] << " posed of "
              << r.metrics["keyframes_chosen"] << ", reprojection error " << r.metrics["mean_reprojection_error_px"]
              << " px, " << r.metrics["seconds_total"] << " s\n  cloud " << (case_dir / "cloud" / "dense.ply").string()
              << ", report " << path.string() << std::endl;
    return kExitOk;
  });
}

namespace {
int RunReconstructCommand(ReconstructCli& cli, const CLI::App& sub, CommandContext& context) {
  const fs::path case_dir = cli.case_dir;
  const io::CaseManifest m = io::LoadCase(case_dir);  // checked before anything is written
  context.AttachCaseLog(case_dir);
  context.WarnIfStale(case_dir, {m.exploration_video, m.calibration});
  return RunReconstructStage(case_dir, cli.options, EffectiveOptions(sub), context);
}
}  // namespace

Command ReconstructCommand() {
  Command c;
  c.name = "reconstruct";
  c.summary = "exploration video -> keyframes -> COLMAP SfM -> dense point cloud (or stereo)";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<ReconstructCli>();
    auto& o = cli->options;
    sub->add_option("--case", cli->case_dir, "case folder")->required();
    sub->add_option("--keyframes", o.keyframes.intervals, "keyframe intervals N")->capture_default_str();
    sub->add_option("--stereo", o.stereo, "auto (two videos in case.json), off, side-by-side, interlaced")
        ->capture_default_str();
    sub->add_flag("!--no-retry", o.retry, "do not retry with twice the keyframes when SfM fails");
    sub->add_option("--colmap-timeout", o.sfm.timeout_s, "limit per COLMAP step [s]")->capture_default_str();
    sub->add_option("--sift-features", o.sfm.max_num_features, "SIFT features per keyframe")->capture_default_str();
    sub->add_option("--dense-scale", o.dense.image_scale, "image scale for stereo matching")->capture_default_str();
    sub->add_option("--min-texture", o.min_texture, "refuse keyframes with fewer corners per megapixel")
        ->capture_default_str();
    return [cli, sub](CommandContext& context) { return RunReconstructCommand(*cli, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
