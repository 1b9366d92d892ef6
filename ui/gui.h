// `resectar gui [CASE] [--step NAME] [--view TAB] [--frame N] [--screenshot FILE] [--quit]`: the desktop workstation
// (issue 9). --step opens that step; --screenshot saves a PNG of the whole window (1600×900)
// once it is drawn; --quit exits after that (tests and the README's pictures use them).
#pragma once

#include <string>

namespace resectar::base {
class OptionSet;
}

namespace resectar::ui {

struct GuiOptions {
  std::string case_dir;    // open this case (positional)
  std::string step = "case";
  int frame = -1;          // with --step live: track and show this live-video frame
  std::string view;        // with --step: show this view tab of the step ("Check images")
  std::string screenshot;  // image of the window (PNG, or JPEG by its suffix)
  bool quit = false;       // exit after the screenshot
  void Declare(base::OptionSet& set);
  bool Check() const;
};

// Runs the application; returns the exit code. Prints a one-line reason and returns 1 when the
// case cannot be opened or the step is not enabled with --screenshot (a test must not pass on
// the wrong window).
int RunGui(const GuiOptions& options);

// Makes the OpenGL default format VTK's Qt widgets need (before a QApplication exists), MSAA
// off; also what the GUI tests call.
void SetDefaultSurfaceFormat();

}  // namespace resectar::ui
