// The `annotate` stage (DESIGN.md §3): the operator's input for the keyframes. Imports annotation
// files made elsewhere after validating them against the case (image size, keyframes, ≥ 4
// non-degenerate initialisation pairs, simple lassos), or, with --simulate, makes them from a
// phantom's ground truth with a person's imprecision. With neither, validates the case's
// annotations/. Existing annotations are a person's work: they are replaced only with --force.
#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/io/annotations.h"
#include "core/phantom/annotate_sim.h"
#include "core/pipeline/stages.h"

namespace resectar::pipeline {

void AnnotateOptions::Declare(base::OptionSet& set) {
  set.Path("contours", contours, "contour strokes JSON to import (annotations/contours.json)");
  set.Path("init", init, "initialisation pairs JSON to import (annotations/init.json)");
  set.Path("crop", crop, "crop lasso JSON to import (annotations/crop.json)");
  set.Flag("simulate", simulate, "make the annotations from the phantom's ground truth");
  set.Flag("force", force, "replace existing annotation files");
  sim.Declare(set);
}

bool AnnotateOptions::Check() const {
  RESECTAR_CHECK_OPTION_MSG(!simulate || (contours.empty() && init.empty() && crop.empty()),
                            "--simulate makes the annotations; do not also import --contours/--init/--crop");
  return sim.Check();
}

namespace {

constexpr const char* kNames[3] = {"contours.json", "init.json", "crop.json"};

// Reads one annotation file against the case and counts what it holds (throws naming the file).
void CountAnnotation(int kind, const fs::path& file, const io::AnnotationContext& ctx, nlohmann::json& metrics) {
  if (kind == 0) metrics["contour_keyframes"] = static_cast<int>(io::ReadContours(file, ctx).keyframes.size());
  if (kind == 1) metrics["init_pairs"] = static_cast<int>(io::ReadInit(file, ctx).pairs.size());
  if (kind == 2) metrics["lassos"] = static_cast<int>(io::ReadCrop(file, ctx).lassos.size());
}

StageOutcome ValidateExisting(const fs::path& dir, const io::AnnotationContext& ctx) {
  StageOutcome out;
  int present = 0;
  for (int k = 0; k < 3; ++k) {
    const fs::path t = dir / kNames[k];
    if (!fs::exists(t)) continue;
    ++present;
    CountAnnotation(k, t, ctx, out.metrics);
    out.inputs.push_back(t.string());
  }
  if (present == 0) {
    throw base::InputError(dir.string() + ": no annotations to check; import them with --contours/--init/--crop, "
                           "or make them on a phantom with --simulate");
  }
  out.message = std::to_string(present) + " annotation file(s) valid";
  return out;
}

StageOutcome Simulate(const fs::path& case_dir, const fs::path targets[3], const AnnotateOptions& o,
                      const io::AnnotationContext& ctx, const base::Progress& p) {
  StageOutcome out;
  p.Report(0.0, "simulating the operator");
  const phantom::SimulatedAnnotations a = phantom::SimulateAnnotations(case_dir, o.sim);
  // What is written is checked like a person's input, all three before any is written.
  io::ParseContours(io::ToJson(a.contours), targets[0].string(), ctx);
  io::ParseInit(io::ToJson(a.init), targets[1].string(), ctx);
  io::ParseCrop(io::ToJson(a.crop), targets[2].string(), ctx);
  p.ThrowIfCancelled();
  io::WriteAnnotation(targets[0], io::ToJson(a.contours));
  io::WriteAnnotation(targets[1], io::ToJson(a.init));
  io::WriteAnnotation(targets[2], io::ToJson(a.crop));
  out.metrics = a.metrics;
  std::string frames;
  for (const auto& k : a.contours.keyframes) frames += (frames.empty() ? "" : ", ") + std::to_string(k.frame);
  out.message = "simulated strokes in keyframes " + frames + ", " + std::to_string(a.init.pairs.size()) +
                " initialisation pairs and a crop lasso in keyframe " + std::to_string(a.init.frame);
  return out;
}

StageOutcome Import(const fs::path targets[3], const AnnotateOptions& o, const io::AnnotationContext& ctx) {
  StageOutcome out;
  const std::string* sources[3] = {&o.contours, &o.init, &o.crop};
  // Validate every file first, then copy their bytes, so a bad file changes nothing.
  for (int k = 0; k < 3; ++k) {
    if (!sources[k]->empty()) CountAnnotation(k, fs::absolute(*sources[k]), ctx, out.metrics);
  }
  int imported = 0;
  for (int k = 0; k < 3; ++k) {
    if (sources[k]->empty()) continue;
    base::WriteFileAtomic(targets[k], base::ReadFileBytes(fs::absolute(*sources[k])));
    ++imported;
  }
  out.message = "imported " + std::to_string(imported) + " annotation file(s)";
  return out;
}

}  // namespace

StageResult RunAnnotate(const fs::path& case_dir, const AnnotateOptions& options, const ProgressCallback& progress,
                        const CancellationToken& cancel) {
  return RunDeclaredStage({"annotate", {}, {"keyframes/keyframes.json"}}, options, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    const fs::path dir = c.dir / "annotations";
    const fs::path targets[3] = {dir / kNames[0], dir / kNames[1], dir / kNames[2]};
    const io::AnnotationContext ctx = io::CaseAnnotationContext(c.dir);
    const bool importing = !options.contours.empty() || !options.init.empty() || !options.crop.empty();
    if (!options.simulate && !importing) return ValidateExisting(dir, ctx);

    // Refuse to replace a person's work by accident (checked before anything is written).
    const std::string* sources[3] = {&options.contours, &options.init, &options.crop};
    for (int k = 0; k < 3; ++k) {
      const bool writes = options.simulate || !sources[k]->empty();
      if (writes && fs::exists(targets[k]) && !options.force) {
        throw base::InputError(targets[k].string() +
                               " exists (annotations are an operator's work); add --force to replace it");
      }
    }
    StageOutcome out = options.simulate ? Simulate(c.dir, targets, options, ctx, p) : Import(targets, options, ctx);
    for (const fs::path& t : targets) {
      if (fs::exists(t)) out.outputs.push_back(t.string());
    }
    out.summary = {"annotations in " + dir.string()};
    return out;
  });
}

}  // namespace resectar::pipeline
