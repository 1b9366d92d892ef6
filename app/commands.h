// The command table (DESIGN.md §3). Only commands that really work are listed; later issues add
// theirs. Each command is one Run<Command>() in its own file.
#pragma once

#include <vector>

#include "app/cli.h"
#include "core/eval/evaluate.h"
#include "core/prep/prepare.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register_case.h"
#include "core/track/live.h"

namespace resectar::app {

Command InfoCommand();
Command DemoCommand();
Command FemCommand();
Command PrepareCommand();
Command PhantomCommand();
Command EvaluateCommand();
Command AnnotateCommand();
Command ReconstructCommand();
Command RegisterCommand();
Command TrackCommand();
Command OverlayCommand();

// The prepare stage on a case, with its report (reports/prepare.json); used by `prepare` and
// `demo`. Rethrows errors after writing a failed report.
int RunPrepareStage(const fs::path& case_dir, const prep::PrepareOptions& options,
                    const nlohmann::json& effective_options, CommandContext& context);

// The evaluate stage on a case, with its report (reports/evaluate.json); used by `evaluate`
// and `demo`. Consistency problems are logged and returned, not thrown.
eval::EvaluateResult RunEvaluateStage(const fs::path& case_dir, const eval::EvaluateOptions& options,
                                      const nlohmann::json& effective_options, CommandContext& context);

// The reconstruct stage with its report; used by `reconstruct` and `demo`. Returns the exit code.
int RunReconstructStage(const fs::path& case_dir, const recon::ReconstructOptions& options,
                        const nlohmann::json& effective_options, CommandContext& context);

// The register stage with its report; used by `register` and `demo`. Returns the exit code.
int RunRegisterStage(const fs::path& case_dir, const reg::CaseRegisterOptions& options,
                     const nlohmann::json& effective_options, CommandContext& context);

// The track and overlay stages with their reports; used by `track`/`overlay` and `demo`.
int RunTrackStage(const fs::path& case_dir, const track::TrackCaseOptions& options,
                  const nlohmann::json& effective_options, CommandContext& context);
int RunOverlayStage(const fs::path& case_dir, const track::OverlayCaseOptions& options,
                    const nlohmann::json& effective_options, CommandContext& context);

inline std::vector<Command> CommandTable() {
  return {InfoCommand(),     PhantomCommand(), PrepareCommand(),  ReconstructCommand(), AnnotateCommand(),
          RegisterCommand(), TrackCommand(),  OverlayCommand(), FemCommand(),     EvaluateCommand(), DemoCommand()};
}

}  // namespace resectar::app
