// `resectar gui [CASE] [--step NAME] [--screenshot FILE] [--quit]`: the desktop workstation
// (ui/gui.h).
#include "app/commands.h"
#include "ui/gui.h"

namespace resectar::app {

Command GuiCommand() {
  Command c;
  c.name = "gui";
  c.summary = "the desktop workstation: the workflow steps, their options and results";
  c.setup = [](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<ui::GuiOptions>();
    options->Declare(set);
    return [options](CommandContext&) {
      base::CheckOptions(*options, "gui");
      return ui::RunGui(*options);
    };
  };
  return c;
}

}  // namespace resectar::app
