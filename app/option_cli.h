// The command-line face of declared options (core/base/option_set.h): every declared option
// becomes one CLI11 flag with its help, unit, range and default; values are parsed and checked
// by the declaration, so a wrong word names the flag.
#pragma once

#include <CLI/CLI.hpp>

#include "core/base/option_set.h"

namespace resectar::app {

// Adds one CLI11 option per declared option of `set` to `sub`. `set` must outlive the parse.
void BindOptions(CLI::App* sub, base::OptionSet& set);

}  // namespace resectar::app
