#include "ui/gui.h"

#include <iostream>

#include <QApplication>
#include <QSurfaceFormat>
#include <QThreadPool>
#include <QTimer>
#include <QVTKOpenGLNativeWidget.h>

#include "core/base/option_set.h"
#include "core/base/options.h"
#include "core/base/error.h"
#include "ui/live_page.h"
#include "ui/main_window.h"

namespace resectar::ui {

void GuiOptions::Declare(base::OptionSet& set) {
  set.Positional("case", case_dir, "case folder to open", /*required=*/false);
  set.String("step", step, "open this step: case, prepare, reconstruct, annotate, ports, register, live, roi-track, safety-volume, replay");
  set.String("view", view, "with --step: show this view of the step (its tab title, e.g. \"Check images\")");
  set.Int("frame", frame, "", "with --step live: track and show this live-video frame (-1: none)", {-1, 1e9});
  set.Path("screenshot", screenshot, "save a PNG of the window once it is drawn");
  set.Flag("quit", quit, "exit after the screenshot");
}

bool GuiOptions::Check() const {
  bool known = false;
  for (const auto& s : Steps()) known = known || step == s.name;
  RESECTAR_CHECK_OPTION_MSG(known, "--step: must be one of case, prepare, reconstruct, annotate, ports, register, live, roi-track, safety-volume, replay");
  return true;
}

void SetDefaultSurfaceFormat() {
  QSurfaceFormat format = QVTKOpenGLNativeWidget::defaultFormat();
  format.setSamples(0);  // MSAA off: pixel-exact screenshots under Mesa
  QSurfaceFormat::setDefaultFormat(format);
}

int RunGui(const GuiOptions& options) {
  SetDefaultSurfaceFormat();
  static int argc = 1;
  static char name[] = "resectar";
  static char* argv[] = {name, nullptr};
  QApplication app(argc, argv);
  QCoreApplication::setOrganizationName("ResectAR");
  QCoreApplication::setApplicationName("ResectAR");
  MainWindow window;
  if (!options.case_dir.empty() && !window.OpenCase(options.case_dir)) {
    std::cerr << "resectar gui: " << options.case_dir << " is not a case folder" << std::endl;
    if (options.quit) return 1;
  }
  if (options.step != "case" && !window.ShowStep(options.step)) {
    std::cerr << "resectar gui: step '" << options.step << "' is not enabled: " << window.StepMissing(options.step)
              << std::endl;
    if (!options.screenshot.empty()) return 1;
  }
  if (!options.view.empty() && !window.ShowView(options.step, options.view)) {
    std::cerr << "resectar gui: step '" << options.step << "' has no view '" << options.view << "'" << std::endl;
    if (!options.screenshot.empty()) return 1;
  }
  window.show();
  int code = 0;
  if (options.step == "live" && options.frame >= 0) {
    try {
      window.Live()->ShowFrame(options.frame);
    } catch (const base::Error& e) {
      std::cerr << "resectar gui: " << e.what() << std::endl;
      if (options.quit) return 1;
    }
  }
  if (!options.screenshot.empty()) {
    // Once the window is drawn: the event loop has run and the window is exposed.
    QTimer::singleShot(300, &window, [&] {
      // The views' background loads (thumbnails, check images) land first.
      QThreadPool::globalInstance()->waitForDone(30000);
      QCoreApplication::processEvents();
      if (!window.grab().save(QString::fromStdString(options.screenshot))) {  // format from the suffix
        std::cerr << "resectar gui: " << options.screenshot << ": cannot write the screenshot" << std::endl;
        code = 1;
      }
      if (options.quit) app.quit();
    });
  }
  const int rc = app.exec();
  return code != 0 ? code : rc;
}

}  // namespace resectar::ui
