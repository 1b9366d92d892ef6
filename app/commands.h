// The command table (DESIGN.md §3). Only commands that really work are listed; later issues add
// theirs. Each command is one Run<Command>() in its own file.
#pragma once

#include <vector>

#include "app/cli.h"

namespace resectar::app {

Command InfoCommand();
Command DemoCommand();
Command FemCommand();
Command PrepareCommand();

inline std::vector<Command> CommandTable() {
  return {InfoCommand(), PrepareCommand(), FemCommand(), DemoCommand()};
}

}  // namespace resectar::app
