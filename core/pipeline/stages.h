// One entry per stage (DESIGN.md §3): Run<Stage>(case, options, progress, cancel) →
// StageResult, the same for the command line and the GUI. Each writes CASE/reports/<stage>.json
// (stage.h); options are checked against their declarations (base::OptionSet), so a bad value
// is a failed result naming the flag.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/base/option_set.h"
#include "core/base/progress.h"
#include "core/eval/evaluate.h"
#include "core/phantom/annotate_sim.h"
#include "core/phantom/phantom.h"
#include "core/pipeline/stage.h"
#include "core/track/session.h"
#include "core/prep/prepare.h"
#include "core/recon/lesion.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register_case.h"
#include "core/track/live.h"
#include "core/track/roi_case.h"
#include "core/track/safety_case.h"

namespace resectar::pipeline {

using base::CancellationToken;
using base::ProgressCallback;

StageResult RunPrepare(const fs::path& case_dir, const prep::PrepareOptions& options,
                       const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
StageResult RunReconstruct(const fs::path& case_dir, const recon::ReconstructOptions& options,
                           const ProgressCallback& progress = {}, const CancellationToken& cancel = {});

// `annotate`: import the operator's files (validated against the case, then copied unchanged),
// --simulate them from a phantom's truth, or (neither) validate what the case has. Existing
// annotations are replaced only with `force`.
struct AnnotateOptions {
  std::string contours, init, crop;  // files to import (empty: not imported)
  bool simulate = false;             // make them from the phantom's ground truth
  bool force = false;                // replace existing annotation files
  phantom::SimulateAnnotationOptions sim;
  void Declare(base::OptionSet& set);
  bool Check() const;
};
StageResult RunAnnotate(const fs::path& case_dir, const AnnotateOptions& options,
                        const ProgressCallback& progress = {}, const CancellationToken& cancel = {});

// localize (issue 18 item 6, seed 002 §4.3): a coloured lesion segmented in the posed keyframes,
// triangulated, placed in the reference frame (recon/lesion.h).
StageResult RunLocalize(const fs::path& case_dir, const recon::LocalizeOptions& options,
                        const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
StageResult RunRegister(const fs::path& case_dir, const reg::CaseRegisterOptions& options,
                        const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
// roi-track (issue 19 item 3): a clicked region tracked in both eyes of a stereo case's live
// video, its point of interest triangulated (track/roi_case.h).
StageResult RunRoiTrack(const fs::path& case_dir, const track::RoiCaseOptions& options,
                        const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
// safety-volume (issue 19 item 2): the EnViSoRS safety area tracked, reconstructed and its
// volume and gauge computed over a stereo case's live video (track/safety_case.h). With
// --simulate the area is a phantom's true tissue patch near the image centre of --frame
// (eval/safety_truth.h) and the tool tips its ground_truth/tool_tips.csv, when it has one.
StageResult RunSafetyVolume(const fs::path& case_dir, const track::SafetyCaseOptions& options,
                            const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
StageResult RunTrack(const fs::path& case_dir, const track::TrackCaseOptions& options,
                     const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
StageResult RunOverlay(const fs::path& case_dir, const track::OverlayCaseOptions& options,
                       const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
// Replays a recorded session (track/session.h) of the case that holds it (SESSION/../..); the
// report is that case's reports/replay.json.
StageResult RunReplay(const track::ReplayOptions& options, const ProgressCallback& progress = {},
                      const CancellationToken& cancel = {});
// The case folder of a session folder (CASE/sessions/<UTC>).
fs::path SessionCase(const fs::path& session);
// A failed evaluation (the phantom's truth inconsistent) is status kFailed with the problems
// as warnings; its metrics are still in the report.
StageResult RunEvaluate(const fs::path& case_dir, const eval::EvaluateOptions& options,
                        const ProgressCallback& progress = {}, const CancellationToken& cancel = {});
// Writes a new case into `out` (new or empty; moved in complete) and its reports/phantom.json.
StageResult RunPhantom(const fs::path& out, const phantom::PhantomOptions& options,
                       const ProgressCallback& progress = {}, const CancellationToken& cancel = {});

// `fem`: the StVK energy of a deformed state, internal forces, element quality, inverted tets.
// Works on any two meshes (no case); the report goes to `report` when given.
struct FemOptions {
  std::string rest;                // rest-state tet mesh (.vtu or .msh)
  std::string deformed;            // deformed state, same topology
  double young = 7.0;              // Young's modulus when the mesh has no young_modulus data [young_unit]
  double poisson = 0.43;           // Poisson's ratio when the mesh has no poisson_ratio data
  std::string young_unit = "kPa";  // unit of --young (and of young_modulus cell data)
  std::string length_unit = "mm";  // unit of the mesh coordinates
  std::string out;                 // write DEF with point data internal_force (.vtu)
  std::string report;              // write the report here (JSON)
  void Declare(base::OptionSet& set);
  bool Check() const;
};
StageResult RunFem(const FemOptions& options, const ProgressCallback& progress = {},
                   const CancellationToken& cancel = {});

// `demo`: the whole pipeline on a copy of a case (the bundled sample by default).
struct DemoOptions {
  std::string case_dir;                // source case; empty: the bundled sample
  std::string out = "resectar-demo";   // working copy (created; must be empty or a previous demo)
  bool force = false;                  // replace a previous demo output in `out`
  void Declare(base::OptionSet& set);
  bool Check() const;
};
// The bundled sample case (sample_cases/kidney of the source tree, else beside the executable).
fs::path DefaultSampleCase();
// Runs info, prepare, reconstruct, annotate --simulate (phantoms), register, track, overlay and
// evaluate on the copy, each with its default options; `on_stage` sees every stage's result as
// it finishes. The demo's own result lists the stages run, skipped and their figures.
StageResult RunDemo(const DemoOptions& options, const ProgressCallback& progress = {},
                    const CancellationToken& cancel = {},
                    const std::function<void(const StageResult&)>& on_stage = {});

// Checks options the way every stage does: the declared constraints (naming the flag), then the
// struct's own Check(). Throws base::InputError.
template <typename Options>
void CheckStageOptions(const Options& options, const std::string& owner) {
  Options copy = options;
  base::OptionSet set(owner);
  copy.Declare(set);
  base::CheckOptionSet(set, [&] { return options.Check(); });
}

// RunStage for a stage over declared options: the report's effective options and the options
// check come from the same declaration, under the stage's name (spec.name).
template <typename Options, typename Body>
StageResult RunDeclaredStage(StageSpec spec, const Options& options, const fs::path& case_dir,
                             const ProgressCallback& progress, const CancellationToken& cancel, Body body) {
  spec.options = base::EffectiveOptions(options, spec.name);
  const std::string name = spec.name;
  return RunStage(spec, case_dir, progress, cancel, [&](const OpenedCase& c, const base::Progress& p) {
    CheckStageOptions(options, name);
    return body(c, p);
  });
}

}  // namespace resectar::pipeline
