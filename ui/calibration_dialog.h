// The Case step's calibration (issue 18): calibrate the case's laparoscope from pattern views
// or a video, or import a calibration in another layout, into the case's camera.yml — the
// `calibrate` stage run from its declared options (the same form as every stage), on a worker
// thread with progress and Cancel. The camera.yml it replaces is kept as camera.previous.yml;
// the stages that used it then show as stale in the Case step.
#pragma once

#include <filesystem>
#include <functional>

#include <QDialog>

namespace resectar::ui {

class StagePage;

class CalibrationDialog : public QDialog {
 public:
  // `on_done` runs on the GUI thread after a successful run (the window refreshes).
  CalibrationDialog(const std::filesystem::path& case_dir, std::function<void()> on_done, QWidget* parent = nullptr);
  StagePage* page() const { return page_; }

 private:
  StagePage* page_ = nullptr;
};

}  // namespace resectar::ui
