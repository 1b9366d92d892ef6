// `resectar prepare --case DIR`: segmentation (surfaces or a label volume) -> repaired surfaces,
// safe margins, tetrahedral StVK model -> CASE/model/ (core paper §2.1).
#include <iostream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/log.h"
#include "core/io/case_manifest.h"
#include "core/prep/prepare.h"

namespace resectar::app {

namespace {

struct PrepareCli {
  std::string case_dir;
  prep::PrepareOptions options;
  bool no_units_check = false;
};

}  // namespace

int RunPrepareStage(const fs::path& case_dir, const prep::PrepareOptions& options,
                    const nlohmann::json& effective_options, CommandContext& context) {
  base::Report report;
  report.command = "prepare";
  report.options = effective_options;
  return RunWithFailureReport(case_dir, report, context, [&] {
    const prep::PrepareResult r = prep::RunPrepare(case_dir, options, context.progress());
    context.console().Finish();
    for (const auto& w : r.warnings) base::LogWarning() << w;
    for (const auto& in : r.inputs) report.inputs.push_back(base::RecordFile(case_dir, in));
    for (const auto& out : r.outputs) report.outputs.push_back(base::RecordFile(case_dir, out));
    report.metrics = r.metrics;
    report.message = r.message;
    const fs::path path = context.WriteReport(case_dir, report);
    std::cout << "prepare: " << r.message << "\n"
              << "  nodes " << r.metrics["nodes"] << ", tets " << r.metrics["tets"]
              << ", quality min " << r.metrics["quality_min"] << " / median "
              << r.metrics["quality_median"] << "\n"
              << "  organ " << r.metrics["organ_volume_ml"] << " ml, tumours "
              << r.metrics["tumour_volume_ml"] << " ml, margins " << r.metrics["margin_volume_ml"]
              << " ml\n  model in " << (case_dir / "model").string() << ", report " << path.string()
              << std::endl;
    return kExitOk;
  });
}

namespace {

int RunPrepareCommand(PrepareCli& cli, const CLI::App& sub, CommandContext& context) {
  const fs::path case_dir = cli.case_dir;
  const io::CaseManifest manifest = io::LoadCase(case_dir);  // checked before anything is written
  cli.options.units_check = !cli.no_units_check;
  context.AttachCaseLog(case_dir);
  std::vector<std::string> inputs;
  for (const auto& [field, path] : manifest.ReferencedPaths()) {
    if (field.rfind("preop.", 0) == 0) inputs.push_back(path);
  }
  context.WarnIfStale(case_dir, inputs);
  return RunPrepareStage(case_dir, cli.options, EffectiveOptions(sub), context);
}

}  // namespace

Command PrepareCommand() {
  Command c;
  c.name = "prepare";
  c.summary = "segmentation -> repaired surfaces, safe margins and a tetrahedral StVK model";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<PrepareCli>();
    auto& o = cli->options;
    sub->add_option("--case", cli->case_dir, "case folder")->required();
    sub->add_option("--mesher", o.mesher, "grid (the paper's 6 mm vertex grid) or tetgen (conforming)")
        ->capture_default_str()->check(CLI::IsMember({"grid", "tetgen"}));
    sub->add_option("--spacing", o.spacing_mm, "grid spacing [mm]")->capture_default_str();
    sub->add_option("--margin", o.margin_mm,
                    "safe margin for every tumour [mm] (default: per tumour from case.json, else 5)");
    sub->add_option("--margin-voxel", o.margin_voxel_mm, "distance-grid spacing for margins [mm] (0: w/8)")
        ->capture_default_str();
    sub->add_option("--tetgen-quality", o.tetgen.radius_edge_ratio, "TetGen radius-edge bound (-q)")
        ->capture_default_str();
    sub->add_option("--tetgen-max-volume", o.tetgen.max_volume_mm3, "TetGen maximum tet volume [mm³] (-a)")
        ->capture_default_str();
    sub->add_option("--tetgen-surface-triangles", o.tetgen_surface_triangles,
                    "decimate the organ surface to about this many triangles for TetGen")
        ->capture_default_str();
    sub->add_option("--target-triangles", o.label_surface.target_triangles,
                    "decimate organ surfaces from label volumes to about this many triangles")
        ->capture_default_str();
    sub->add_flag("--no-units-check", cli->no_units_check, "accept an organ whose size looks like a unit mistake");
    return [cli, sub](CommandContext& context) { return RunPrepareCommand(*cli, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
