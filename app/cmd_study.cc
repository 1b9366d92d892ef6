// `resectar study --study FILE [--out DIR] [--no-case-check]`: the ex-vivo study's statistics —
// negative-margin rates with Wilson intervals, Fisher's exact p between groups, per participant
// (study_stage.h, eval/study.h).
#include "app/commands.h"
#include "core/pipeline/simulate_study.h"
#include "core/pipeline/study_stage.h"

namespace resectar::app {

Command StudyCommand() {
  Command c;
  c.name = "study";
  c.summary = "the study's statistics from a study file: negative-margin rates per group, Fisher's exact p";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<pipeline::StudyOptions>();
    options->Declare(set);
    return [options](CommandContext& context) {
      return context.Finish(pipeline::RunStudy(*options, context.progress(), context.cancel()));
    };
  };
  return c;
}

Command SimulateStudyCommand() {
  Command c;
  c.name = "simulate-study";
  c.summary = "the ex-vivo study on simulated kidneys: the real pipeline, simulated surgeons with TAV, TB and no AR";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<pipeline::SimulateStudyOptions>();
    options->Declare(set);
    return [options](CommandContext& context) {
      return context.Finish(pipeline::RunSimulateStudy(*options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
