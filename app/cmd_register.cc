// `resectar register --case DIR`: the initial deformable registration (core paper §2.3):
// contour fragments, PnP + scale, rigid baseline, stiff-to-flexible Gauss-Newton -> registration/.
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/io/case_manifest.h"

namespace resectar::app {

namespace {
struct RegisterCli {
  std::string case_dir;
  reg::CaseRegisterOptions options;
  bool rigid_only = false;
};
}  // namespace

int RunRegisterStage(const fs::path& case_dir, const reg::CaseRegisterOptions& options,
                     const nlohmann::json& effective_options, CommandContext& context) {
  base::Report report;
  report.command = "register";
  report.options = effective_options;
  return RunWithFailureReport(case_dir, report, context, [&] {
    const reg::CaseRegisterResult r =
        reg::RunRegister(case_dir, options, context.progress(), [](const std::string& line) { base::LogDebug() << line; });
    const fs::path path =
        WriteStageReport(case_dir, report, context, r.ok, r.message, r.metrics, r.inputs, r.outputs, r.warnings);
    if (!r.ok) {
      std::cerr << "resectar register: " << r.message << " (report " << path.string() << "; registration/ unchanged)"
                << std::endl;
      return kExitFailed;
    }
    const auto& m = r.metrics;
    std::cout << "register: " << r.message << "\n  initialisation: PnP RMS " << m["init_reprojection_rms_px"]
              << " px, s₀ " << m["init_scale"] << (m["scale_fixed"].get<bool>() ? " (fixed)" : "") << "\n  rigid baseline: median "
              << m["rigid_point_median_mm"] << " mm, contour " << m["rigid_contour_median_px"] << " px\n  "
              << m["iterations"] << " iterations, " << m["seconds_optimisation"] << " s\n  results "
              << (case_dir / "registration").string() << ", report " << path.string() << std::endl;
    return kExitOk;
  });
}

namespace {
int RunRegisterCommand(RegisterCli& cli, const CLI::App& sub, CommandContext& context) {
  const fs::path case_dir = cli.case_dir;
  io::LoadCase(case_dir);  // checked before anything is written
  context.AttachCaseLog(case_dir);
  context.WarnIfStale(case_dir, {"model/model.json", "keyframes/keyframes.json", "cloud/dense.ply", "annotations/init.json"});
  if (cli.rigid_only) cli.options.solver.deformable = false;
  return RunRegisterStage(case_dir, cli.options, EffectiveOptions(sub), context);
}
}  // namespace

Command RegisterCommand() {
  Command c;
  c.name = "register";
  c.summary = "initial deformable registration: contours, PnP + scale, stiff-to-flexible Gauss-Newton";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<RegisterCli>();
    auto& o = cli->options.solver;
    sub->add_option("--case", cli->case_dir, "case folder")->required();
    sub->add_option("--terms", o.terms, "data terms: both, points (cloud only), contours (contours only)")->capture_default_str();
    sub->add_option("--scale", o.scale, "auto (fixed for a stereo reconstruction), free, fixed")->capture_default_str();
    sub->add_option("--fixed-scale", o.fixed_scale, "mm per SfM unit with --scale fixed (default: the stereo one)");
    sub->add_option("--preset", o.preset, "organ preset in resources/registration.json (default: the model's organ type)");
    sub->add_option("--lambda-contour", o.lambda_contour, "contour weight (overrides the preset)");
    sub->add_option("--lambda-internal", o.lambda_internal, "final internal-energy weight (overrides the preset)");
    sub->add_option("--levels", o.levels, "stiff-to-flexible levels")->capture_default_str();
    sub->add_option("--iterations", o.iterations_per_level, "Gauss-Newton iterations per level")->capture_default_str();
    sub->add_option("--max-points", o.max_points, "cloud points used (even subsample; 0 = all)")->capture_default_str();
    sub->add_flag("--rigid", cli->rigid_only, "only the rigid + scale baseline");
    sub->add_flag("--ceres-lm", o.ceres_lm, "Ceres' Levenberg-Marquardt instead of Gauss-Newton (comparison)");
    sub->add_option("--max-median-mm", o.max_median_point_mm, "fail when the median cloud distance exceeds this")->capture_default_str();
    sub->add_option("--threads", o.threads, "worker threads (0 = all cores)")->capture_default_str();
    return [cli, sub](CommandContext& context) { return RunRegisterCommand(*cli, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
