// `resectar annotate --case DIR [--contours F] [--init F] [--crop F] | --simulate [--seed N]`:
// the operator's input for the keyframes (DESIGN.md §3). Imports annotation files made
// elsewhere after validating them against the case (image size, keyframes, ≥ 4 non-degenerate
// initialisation pairs, simple lassos), or, with --simulate, makes them from a phantom's
// ground truth with a person's imprecision. With neither, validates the case's annotations/.
// Existing annotations are a person's work: they are replaced only with --force.
#include <iostream>
#include <sstream>

#include "app/commands.h"
#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/io/annotations.h"
#include "core/io/case_manifest.h"
#include "core/phantom/annotate_sim.h"

namespace resectar::app {

namespace {

struct AnnotateCli {
  std::string case_dir;
  std::string contours, init, crop;  // files to import
  bool simulate = false;
  bool force = false;
  std::string keyframes;  // comma-separated frame indices (until reconstruct chooses them)
  phantom::SimulateAnnotationOptions sim;
};

std::vector<int> ParseFrameList(const std::string& text) {
  std::vector<int> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (item.empty()) continue;
    std::size_t used = 0;
    int v = -1;
    try {
      v = std::stoi(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != item.size() || v < 0) {
      throw base::InputError("--keyframes: '" + item + "' is not a frame index (expected e.g. 0,30,60)");
    }
    out.push_back(v);
  }
  return out;
}

int RunAnnotate(AnnotateCli& cli, const CLI::App& sub, CommandContext& context) {
  const fs::path case_dir = cli.case_dir;
  io::LoadCase(case_dir);
  const bool importing = !cli.contours.empty() || !cli.init.empty() || !cli.crop.empty();
  if (cli.simulate && importing) {
    throw base::InputError("annotate: --simulate makes the annotations; do not also import --contours/--init/--crop");
  }
  const fs::path dir = case_dir / "annotations";
  const fs::path targets[3] = {dir / "contours.json", dir / "init.json", dir / "crop.json"};
  const io::AnnotationContext ctx = io::CaseAnnotationContext(case_dir);
  base::Report report;
  report.options = EffectiveOptions(sub);

  if (!cli.simulate && !importing) {
    // Validate what the case has.
    context.AttachCaseLog(case_dir);
    int present = 0;
    for (const fs::path& t : targets) {
      if (!fs::exists(t)) continue;
      ++present;
      if (t.filename() == "contours.json") {
        const auto c = io::ReadContours(t, ctx);
        report.metrics["contour_keyframes"] = static_cast<int>(c.keyframes.size());
      } else if (t.filename() == "init.json") {
        report.metrics["init_pairs"] = static_cast<int>(io::ReadInit(t, ctx).pairs.size());
      } else {
        report.metrics["lassos"] = static_cast<int>(io::ReadCrop(t, ctx).lassos.size());
      }
      report.inputs.push_back(base::RecordFile(case_dir, t));
    }
    if (present == 0) {
      throw base::InputError(dir.string() + ": no annotations to check; import them with --contours/--init/--crop, "
                             "or make them on a phantom with --simulate");
    }
    report.message = std::to_string(present) + " annotation file(s) valid";
    context.WriteReport(case_dir, report);
    std::cout << "annotate: " << report.message << " in " << dir.string() << std::endl;
    return kExitOk;
  }

  // Refuse to replace a person's work by accident (checked before anything is written).
  std::vector<fs::path> would_replace;
  for (int k = 0; k < 3; ++k) {
    const bool writes = cli.simulate || !(k == 0 ? cli.contours : k == 1 ? cli.init : cli.crop).empty();
    if (writes && fs::exists(targets[k])) would_replace.push_back(targets[k]);
  }
  if (!would_replace.empty() && !cli.force) {
    throw base::InputError(would_replace.front().string() + " exists (annotations are an operator's work); add --force to replace it");
  }

  context.AttachCaseLog(case_dir);
  if (cli.simulate) {
    cli.sim.keyframes = ParseFrameList(cli.keyframes);
    context.progress().Report(0.0, "simulating the operator");
    const phantom::SimulatedAnnotations a = phantom::SimulateAnnotations(case_dir, cli.sim);
    // What is written is checked like a person's input.
    io::ParseContours(io::ToJson(a.contours), targets[0].string(), ctx);
    io::ParseInit(io::ToJson(a.init), targets[1].string(), ctx);
    io::ParseCrop(io::ToJson(a.crop), targets[2].string(), ctx);
    io::WriteAnnotation(targets[0], io::ToJson(a.contours));
    io::WriteAnnotation(targets[1], io::ToJson(a.init));
    io::WriteAnnotation(targets[2], io::ToJson(a.crop));
    report.metrics = a.metrics;
    std::string frames;
    for (const auto& k : a.contours.keyframes) frames += (frames.empty() ? "" : ", ") + std::to_string(k.frame);
    report.message = "simulated strokes in keyframes " + frames + ", " + std::to_string(a.init.pairs.size()) +
                     " initialisation pairs and a crop lasso in keyframe " + std::to_string(a.init.frame);
  } else {
    // Validate every file first, then copy their bytes, so a bad file changes nothing.
    const std::string* sources[3] = {&cli.contours, &cli.init, &cli.crop};
    for (int k = 0; k < 3; ++k) {
      if (sources[k]->empty()) continue;
      if (k == 0) report.metrics["contour_keyframes"] = static_cast<int>(io::ReadContours(*sources[k], ctx).keyframes.size());
      if (k == 1) report.metrics["init_pairs"] = static_cast<int>(io::ReadInit(*sources[k], ctx).pairs.size());
      if (k == 2) report.metrics["lassos"] = static_cast<int>(io::ReadCrop(*sources[k], ctx).lassos.size());
    }
    int imported = 0;
    for (int k = 0; k < 3; ++k) {
      if (sources[k]->empty()) continue;
      base::WriteFileAtomic(targets[k], base::ReadFileBytes(*sources[k]));
      ++imported;
    }
    report.message = "imported " + std::to_string(imported) + " annotation file(s)";
  }
  for (const fs::path& t : targets) {
    if (fs::exists(t)) report.outputs.push_back(base::RecordFile(case_dir, t));
  }
  context.console().Finish();
  const fs::path path = context.WriteReport(case_dir, report);
  std::cout << "annotate: " << report.message << "; in " << dir.string() << " (report " << path.string() << ")" << std::endl;
  return kExitOk;
}

}  // namespace

Command AnnotateCommand() {
  Command c;
  c.name = "annotate";
  c.summary = "import (and validate) the operator's keyframe annotations, or --simulate them on a phantom";
  c.setup = [](CLI::App* sub) {
    auto cli = std::make_shared<AnnotateCli>();
    auto& s = cli->sim;
    sub->add_option("--case", cli->case_dir, "case folder")->required();
    sub->add_option("--contours", cli->contours, "contour strokes JSON to import (annotations/contours.json)");
    sub->add_option("--init", cli->init, "initialisation pairs JSON to import (annotations/init.json)");
    sub->add_option("--crop", cli->crop, "crop lasso JSON to import (annotations/crop.json)");
    sub->add_flag("--simulate", cli->simulate, "make the annotations from the phantom's ground truth");
    sub->add_flag("--force", cli->force, "replace existing annotation files");
    sub->add_option("--seed", s.seed, "random seed of the simulated operator")->capture_default_str();
    sub->add_option("--keyframes", cli->keyframes,
                    "frames to annotate, e.g. 0,30,60 (default: keyframes/keyframes.json)");
    sub->add_option("--contour-keyframes", s.contour_keyframes, "keyframes that get strokes")->capture_default_str();
    sub->add_option("--stroke-offset", s.stroke_offset_px, "how far strokes stray from the silhouette [px]")
        ->capture_default_str();
    sub->add_option("--init-pairs", s.init_pairs, "initialisation correspondences (>= 4)")->capture_default_str();
    sub->add_option("--init-pixel-noise", s.init_pixel_noise_px, "[px]")->capture_default_str();
    sub->add_option("--init-model-noise", s.init_model_noise_mm, "[mm]")->capture_default_str();
    sub->add_option("--lasso-margin", s.lasso_margin_px, "surroundings kept by the crop lasso [px]")->capture_default_str();
    return [cli, sub](CommandContext& context) { return RunAnnotate(*cli, *sub, context); };
  };
  return c;
}

}  // namespace resectar::app
