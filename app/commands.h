// The command table (DESIGN.md §3). Only commands that really work are listed; later issues add
// theirs. Each command is option binding plus one call into core/pipeline, in its own file.
#pragma once

#include <vector>

#include "app/cli.h"
#include "core/pipeline/stages.h"

namespace resectar::app {

Command InfoCommand();
Command DemoCommand();
Command FemCommand();
Command PrepareCommand();
Command PhantomCommand();
Command EvaluateCommand();
Command AnnotateCommand();
Command ReconstructCommand();
Command LocalizeCommand();
Command RegisterCommand();
Command TrackCommand();
Command OverlayCommand();
Command GuiCommand();
Command NewCaseCommand();
Command PortsCommand();
Command StudyCommand();
Command SimulateStudyCommand();
Command ReplayCommand();
Command CalibrateCommand();
Command HandEyeCommand();
Command StereoCommand();
Command RoiTrackCommand();
Command SafetyVolumeCommand();

inline std::vector<Command> CommandTable() {
  return {InfoCommand(),     NewCaseCommand(), PhantomCommand(), PrepareCommand(), ReconstructCommand(), LocalizeCommand(), AnnotateCommand(), PortsCommand(),
          RegisterCommand(), TrackCommand(),   OverlayCommand(), ReplayCommand(), CalibrateCommand(), HandEyeCommand(), StereoCommand(), RoiTrackCommand(), SafetyVolumeCommand(), FemCommand(),         EvaluateCommand(), StudyCommand(), SimulateStudyCommand(),
          DemoCommand(),     GuiCommand()};
}

}  // namespace resectar::app
