// One workflow step that runs a stage of core/pipeline (issue 9): the stage's options as a form
// generated from their declaration, Run and Cancel, a progress bar with the phase, and the
// result (message, summary, report). The stage runs on a worker thread; progress and the result
// come back to the GUI thread as queued calls, so long work never blocks the event loop. Beside
// the controls, the step's views are tabs (added by the window: 3D views, plots, images), with a
// Log tab that shows the stage's log lines (COLMAP's among them) as they come. Esc cancels.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <QWidget>

#include "core/base/option_set.h"
#include "core/base/progress.h"
#include "core/pipeline/stage.h"

class QLabel;
class QPlainTextEdit;
class QVBoxLayout;
class QProgressBar;
class QPushButton;
class QTabWidget;
class QThread;
class QTimer;

namespace resectar::ui {

namespace fs = std::filesystem;

using StageRunner = std::function<pipeline::StageResult(const fs::path& case_dir, const base::ProgressCallback&,
                                                        const base::CancellationToken&)>;

class StagePage : public QWidget {
 public:
  // `options` is the declared options object the form edits and `run` reads (both own it).
  StagePage(const QString& title, std::shared_ptr<base::OptionSet> options, StageRunner run, QWidget* parent = nullptr);
  ~StagePage() override;

  void SetCase(const fs::path& case_dir);
  const fs::path& case_dir() const { return case_dir_; }
  // A view tab (before the Log tab); `refresh` shows what the case has now. It runs on the GUI
  // thread when the case changes or a run ends — at once for the tab on screen, otherwise when
  // the tab is next shown (reading and rendering hidden views would stall the event loop).
  void AddView(const QString& title, QWidget* view, std::function<void()> refresh = {});
  // A refresher of the step's own controls, run at once whether shown or not (cheap).
  void AddRefresher(std::function<void()> refresh) { refreshers_.push_back(std::move(refresh)); }
  // A double-click on a view: the views fill the page (the controls hidden), and back.
  void ToggleMaximised();
  bool maximised() const;
  std::function<void(bool)> on_maximised;  // the window hides its step bar meanwhile
  // Re-reads the case into every view.
  void RefreshViews();
  // A widget under the Run/Cancel buttons (the step's own controls: margins, Accept, ...).
  void AddControls(QWidget* controls);
  QTabWidget* views() const { return views_; }
  QPlainTextEdit* log() const { return log_; }
  base::OptionSet& options() { return *options_; }
  // The case's readiness for this step: "" enables Run, otherwise it is shown.
  void SetMissing(const std::string& missing);
  // Starts the stage (as the Run button does); false when it cannot start.
  bool Run();
  void Cancel();
  bool running() const { return thread_ != nullptr; }
  // The last finished result (for tests and the window's step bar).
  const pipeline::StageResult* last_result() const { return last_.get(); }
  // Called on the GUI thread when a run ends (the window refreshes the step bar).
  std::function<void(const pipeline::StageResult&)> on_finished;
  // Called on the GUI thread with each progress report (the Case step's "Run all" mirrors it).
  std::function<void(double, const std::string&)> on_progress;

 protected:
  void showEvent(QShowEvent* event) override;
  void keyPressEvent(QKeyEvent* event) override;

 private:
  void Finished(pipeline::StageResult r);
  void FlushLog();

  std::shared_ptr<base::OptionSet> options_;
  StageRunner run_;
  fs::path case_dir_;
  base::CancellationToken cancel_;
  QThread* thread_ = nullptr;
  std::unique_ptr<pipeline::StageResult> last_;
  QLabel* missing_label_;
  QLabel* error_label_;
  QPushButton* run_button_;
  QPushButton* cancel_button_;
  QProgressBar* progress_;
  QLabel* phase_;
  QPlainTextEdit* result_;
  QVBoxLayout* controls_layout_;
  QWidget* left_;
  QWidget* form_;
  QTabWidget* views_;
  QPlainTextEdit* log_;
  QTimer* log_timer_;
  std::vector<std::function<void()>> refreshers_;
  struct ViewRefresh {
    QWidget* view;
    std::function<void()> refresh;
    bool dirty = true;
  };
  std::vector<ViewRefresh> view_refreshers_;
  void RefreshShownView();
  void Guarded(const std::function<void()>& refresh);
  // Log lines from the worker (any thread), flushed into the Log tab by log_timer_.
  std::shared_ptr<struct LogBuffer> log_buffer_;
  int log_sink_ = -1;
};

// A page for an options struct with Declare(): the struct lives as long as the page. `configure`
// adjusts the copy a run uses, on the worker thread (the Register page's iteration callback).
template <typename Options, typename Run>
StagePage* MakeStagePage(const QString& title, Run run, std::function<void(Options&)> configure = {},
                         QWidget* parent = nullptr) {
  auto options = std::make_shared<Options>();
  auto set = std::shared_ptr<base::OptionSet>(new base::OptionSet(title.toLower().toStdString()),
                                              [options](base::OptionSet* s) { delete s; });
  options->Declare(*set);
  return new StagePage(
      title, set,
      [options, run, configure](const fs::path& c, const base::ProgressCallback& p, const base::CancellationToken& t) {
        Options o = *options;  // the form is disabled while a run reads it
        if (configure) configure(o);
        return run(c, o, p, t);
      },
      parent);
}

}  // namespace resectar::ui
