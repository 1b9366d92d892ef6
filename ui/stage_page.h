// One workflow step that runs a stage of core/pipeline (issue 9): the stage's options as a form
// generated from their declaration, Run and Cancel, a progress bar with the phase, and the
// result (message, summary, report). The stage runs on a worker thread; progress and the result
// come back to the GUI thread as queued calls, so long work never blocks the event loop.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include <QWidget>

#include "core/base/option_set.h"
#include "core/base/progress.h"
#include "core/pipeline/stage.h"

class QLabel;
class QPlainTextEdit;
class QProgressBar;
class QPushButton;
class QThread;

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

 private:
  void Finished(pipeline::StageResult r);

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
};

// A page for an options struct with Declare(): the struct lives as long as the page.
template <typename Options, typename Run>
StagePage* MakeStagePage(const QString& title, Run run, QWidget* parent = nullptr) {
  auto options = std::make_shared<Options>();
  auto set = std::shared_ptr<base::OptionSet>(new base::OptionSet(title.toLower().toStdString()),
                                              [options](base::OptionSet* s) { delete s; });
  options->Declare(*set);
  return new StagePage(
      title, set,
      [options, run](const fs::path& c, const base::ProgressCallback& p, const base::CancellationToken& t) {
        return run(c, *options, p, t);
      },
      parent);
}

}  // namespace resectar::ui
