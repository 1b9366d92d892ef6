// The workstation's main window (issue 9): a step bar along the side — Case, Prepare,
// Reconstruct, Annotate, Register, Live AR, Replay — each step enabled once its inputs exist
// (pipeline::MissingInputs) and naming what is missing, each with its own page.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <QMainWindow>

#include "core/pipeline/readiness.h"
#include "core/pipeline/stage.h"
#include "ui/background.h"

class QListWidget;
class QPlainTextEdit;
class QStackedWidget;
class QTableWidget;
class QLabel;
class QProgressBar;
class QPushButton;

namespace resectar::ui {

namespace fs = std::filesystem;

class CalibrationDialog;
class ConvergencePlot;
class LivePage;
class ReplayPage;
class StagePage;

// The steps, in order, with their --step names.
struct StepInfo {
  const char* name;   // "case", "prepare", ...
  const char* title;  // "Case", "Prepare", ...
};
const std::vector<StepInfo>& Steps();

class MainWindow : public QMainWindow {
 public:
  explicit MainWindow(QWidget* parent = nullptr);

  // Opens a case folder (remembered among the recent cases); false with a message when it is not
  // a case.
  bool OpenCase(const fs::path& dir);
  const fs::path& case_dir() const { return case_dir_; }
  // Shows a step by its --step name; false when unknown or not enabled.
  bool ShowStep(const std::string& name);
  // Shows the view tab titled `title` (case-insensitive) of a stage step; false when it has none.
  bool ShowView(const std::string& step, const std::string& title);
  // Whether a step is enabled, and what it says is missing ("" when enabled).
  bool StepEnabled(const std::string& name) const;
  std::string StepMissing(const std::string& name) const;
  // The page of a stage step (prepare, reconstruct, annotate, register, live), else nullptr.
  StagePage* Page(const std::string& name) const;
  LivePage* Live() const { return live_; }
  ReplayPage* Replay() const { return replay_; }
  // Re-reads the case: the summary and every step's readiness.
  void Refresh();
  // The Case step's calibration dialog for the open case (nullptr without a case).
  CalibrationDialog* OpenCalibration();
  // The Case step's "Run all": prepare, reconstruct, annotate (when the case has no
  // annotations), register, one after the other, each with its progress bar; stops at the
  // first failure. False when it cannot start.
  bool RunAll();
  bool running_all() const { return run_all_next_ >= 0; }
  const QLabel* run_all_status() const { return run_all_status_; }
  static const std::vector<std::string>& RunAllStages();
  // The stages' states as the Case step last showed them (filled off the GUI thread).
  const std::vector<pipeline::StageState>& stage_states() const { return stage_states_; }

 private:
  QWidget* MakeCasePage();
  QWidget* MakeRunAll();
  void ShowStageStates(const std::vector<pipeline::StageState>& states);
  void RunAllStart();
  void RunAllEnd();
  void RunAllProgress(const std::string& stage, double f, const std::string& message);
  void RunAllFinished(const std::string& stage, const pipeline::StageResult& r);
  void RememberRecent(const fs::path& dir);

  fs::path case_dir_;
  QListWidget* steps_;
  QStackedWidget* pages_;
  QLabel* case_label_;
  QPlainTextEdit* summary_;
  QListWidget* recent_;
  std::vector<std::string> missing_;   // per step
  std::vector<StagePage*> stage_pages_;  // per step (nullptr for case, live and replay)
  LivePage* live_ = nullptr;
  ReplayPage* replay_ = nullptr;
  ConvergencePlot* plot_ = nullptr;
  QPushButton* run_all_ = nullptr;
  QPushButton* calibrate_button_ = nullptr;
  QLabel* run_all_status_ = nullptr;
  std::vector<QProgressBar*> run_all_bars_;
  std::vector<QLabel*> run_all_phases_;
  int run_all_next_ = -1;  // the stage Run all is at, -1 when idle
  QTableWidget* stages_ = nullptr;
  std::vector<pipeline::StageState> stage_states_;
  LoadGeneration stage_loads_;
};

}  // namespace resectar::ui
