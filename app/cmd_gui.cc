// `resectar gui [CASE] [--step NAME] [--frame N] [--screenshot FILE] [--quit]`: the desktop
// workstation (ui/gui.h).
#include "app/commands.h"
#include "ui/gui.h"

namespace resectar::app {

Command GuiCommand() {
  return OptionsCommand<ui::GuiOptions>("gui", "the desktop workstation: the workflow steps, their options and results",
                                        [](const ui::GuiOptions& o, CommandContext&) {
                                          base::CheckOptions(o, "gui");
                                          return ui::RunGui(o);
                                        });
}

}  // namespace resectar::app
