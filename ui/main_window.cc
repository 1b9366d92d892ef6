#include "ui/main_window.h"
#include "ui/new_case_dialog.h"

#include <QFileDialog>
#include <QHBoxLayout>
#include <QLabel>
#include <QListWidget>
#include <QGroupBox>
#include <QGridLayout>
#include <QMessageBox>
#include <QPointer>
#include <QProgressBar>
#include <QPlainTextEdit>
#include <QPushButton>
#include <QSettings>
#include <QStackedWidget>
#include <QHeaderView>
#include <QTabWidget>
#include <QTableWidget>
#include <QVBoxLayout>

#include "core/base/error.h"
#include "core/io/case_manifest.h"
#include "core/io/describe.h"
#include "core/pipeline/ports_stage.h"
#include "core/pipeline/readiness.h"
#include "core/pipeline/stages.h"
#include "core/reg/register.h"
#include "ui/background.h"
#include "ui/calibration_dialog.h"
#include "ui/convergence_plot.h"
#include "ui/live_page.h"
#include "ui/replay_page.h"
#include "ui/stage_page.h"
#include "ui/step_views.h"

namespace resectar::ui {

const std::vector<StepInfo>& Steps() {
  static const std::vector<StepInfo> steps = {{"case", "Case"},         {"prepare", "Prepare"},
                                              {"reconstruct", "Reconstruct"}, {"annotate", "Annotate"},
                                              {"ports", "Ports"},             {"register", "Register"}, {"live", "Live AR"},
                                              {"roi-track", "ROI track (stereo)"},
                                              {"safety-volume", "Safety volume (stereo)"}, {"replay", "Replay"}};
  return steps;
}

namespace {

int StepIndex(const std::string& name) {
  for (std::size_t i = 0; i < Steps().size(); ++i) {
    if (name == Steps()[i].name) return static_cast<int>(i);
  }
  return -1;
}

}  // namespace

MainWindow::MainWindow(QWidget* parent) : QMainWindow(parent) {
  setWindowTitle("ResectAR");
  auto* central = new QWidget;
  auto* layout = new QHBoxLayout(central);
  layout->setContentsMargins(0, 0, 0, 0);
  steps_ = new QListWidget;
  steps_->setObjectName("steps");
  steps_->setFixedWidth(250);
  steps_->setWordWrap(true);
  steps_->setHorizontalScrollBarPolicy(Qt::ScrollBarAlwaysOff);
  // A dark step bar (its colour is asserted by the screenshot test).
  steps_->setStyleSheet(
      "QListWidget { background: #1f2a36; color: #e8edf2; font-size: 15px; border: none; }"
      "QListWidget::item { padding: 10px 12px; }"
      "QListWidget::item:selected { background: #2e86c1; color: white; }"
      "QListWidget::item:disabled { color: #7f8c99; }");
  pages_ = new QStackedWidget;
  layout->addWidget(steps_);
  layout->addWidget(pages_, 1);
  setCentralWidget(central);

  stage_pages_.assign(Steps().size(), nullptr);
  missing_.assign(Steps().size(), "open a case first");
  for (std::size_t i = 0; i < Steps().size(); ++i) {
    const std::string name = Steps()[i].name;
    auto* item = new QListWidgetItem(Steps()[i].title, steps_);
    item->setData(Qt::UserRole, QString::fromStdString(name));
    QWidget* page = nullptr;
    StagePage* sp = nullptr;
    if (name == "case") {
      page = MakeCasePage();
    } else if (name == "prepare") {
      sp = MakeStagePage<prep::PrepareOptions>("Prepare", pipeline::RunPrepare);
      AddPrepareViews(sp, [this] { Refresh(); });
    } else if (name == "reconstruct") {
      sp = MakeStagePage<recon::ReconstructOptions>("Reconstruct", pipeline::RunReconstruct);
      AddReconstructViews(sp);
    } else if (name == "annotate") {
      sp = MakeStagePage<pipeline::AnnotateOptions>("Annotate", pipeline::RunAnnotate);
      AddAnnotateViews(sp);
    } else if (name == "ports") {
      sp = MakeStagePage<pipeline::PortsOptions>("Ports", pipeline::RunPorts);
      AddPortsViews(sp);
    } else if (name == "register") {
      // The convergence plot is fed live: each iteration is posted to the GUI thread.
      plot_ = new ConvergencePlot;
      QPointer<ConvergencePlot> plot(plot_);
      sp = MakeStagePage<reg::CaseRegisterOptions>(
          "Register", pipeline::RunRegister, [plot](reg::CaseRegisterOptions& o) {
            QMetaObject::invokeMethod(plot.data(), [plot] { if (plot) plot->Clear(); }, Qt::QueuedConnection);
            o.solver.on_iteration = [plot](const reg::IterationRecord& r) {
              QMetaObject::invokeMethod(plot.data(), [plot, r] { if (plot) plot->Add(r); }, Qt::QueuedConnection);
            };
          });
      AddRegisterViews(sp, plot_, [this] { Refresh(); });
    } else if (name == "roi-track") {
      sp = MakeStagePage<track::RoiCaseOptions>("ROI track", pipeline::RunRoiTrack);
      AddRoiViews(sp);
    } else if (name == "safety-volume") {
      sp = MakeStagePage<track::SafetyCaseOptions>("Safety volume", pipeline::RunSafetyVolume);
      AddSafetyViews(sp);
    } else if (name == "live") {
      live_ = new LivePage;
      live_->on_surgeon_mode = [this](bool on) { steps_->setVisible(!on); };
      page = live_;
    } else {
      replay_ = new ReplayPage;
      page = replay_;
    }
    if (sp) {
      sp->on_finished = [this, name](const pipeline::StageResult& r) {
        Refresh();
        RunAllFinished(name, r);
      };
      sp->on_progress = [this, name](double f, const std::string& message) { RunAllProgress(name, f, message); };
      sp->on_maximised = [this](bool on) { steps_->setVisible(!on); };
      page = sp;
      stage_pages_[i] = sp;
    }
    pages_->addWidget(page);
  }
  connect(steps_, &QListWidget::currentRowChanged, pages_, &QStackedWidget::setCurrentIndex);
  Refresh();
  steps_->setCurrentRow(0);
  resize(1600, 900);
}

QWidget* MainWindow::MakeCasePage() {
  auto* w = new QWidget;
  auto* layout = new QVBoxLayout(w);
  layout->addWidget(new QLabel("<h2>Case</h2>"));
  case_label_ = new QLabel("No case open.");
  case_label_->setObjectName("case-label");
  layout->addWidget(case_label_);
  auto* buttons = new QHBoxLayout;
  auto* open = new QPushButton("Open case…");
  open->setObjectName("open-case");
  buttons->addWidget(open);
  auto* create = new QPushButton("New case from files…");
  create->setObjectName("new-case");
  buttons->addWidget(create);
  calibrate_button_ = new QPushButton("Calibration…");
  calibrate_button_->setObjectName("calibration");
  calibrate_button_->setToolTip("calibrate the case's laparoscope from pattern views, or import a calibration");
  calibrate_button_->setEnabled(false);
  buttons->addWidget(calibrate_button_);
  buttons->addStretch(1);
  layout->addLayout(buttons);
  layout->addWidget(new QLabel("Recent cases (double-click to open):"));
  recent_ = new QListWidget;
  recent_->setObjectName("recent");
  recent_->setMaximumHeight(120);
  layout->addWidget(recent_);
  layout->addWidget(MakeRunAll());
  layout->addWidget(new QLabel("Stages: the last result of each, its warnings, and the inputs changed since it ran (stale):"));
  stages_ = new QTableWidget(0, 5);
  stages_->setObjectName("stages");
  stages_->setHorizontalHeaderLabels({"Stage", "Result", "Took", "Warnings", "Stale: inputs changed since"});
  stages_->horizontalHeader()->setStretchLastSection(true);
  stages_->verticalHeader()->setVisible(false);
  stages_->setEditTriggers(QAbstractItemView::NoEditTriggers);
  stages_->setSelectionMode(QAbstractItemView::NoSelection);
  stages_->setMinimumHeight(250);
  layout->addWidget(stages_, 1);
  layout->addWidget(new QLabel("Summary (as `resectar info` gives it):"));
  summary_ = new QPlainTextEdit;
  summary_->setObjectName("summary");
  summary_->setReadOnly(true);
  summary_->setFont(QFont("Monospace"));
  layout->addWidget(summary_, 1);
  connect(open, &QPushButton::clicked, this, [this] {
    const QString dir = QFileDialog::getExistingDirectory(this, "Open a case folder");
    if (!dir.isEmpty()) OpenCase(dir.toStdString());
  });
  connect(calibrate_button_, &QPushButton::clicked, this, [this] { OpenCalibration(); });
  connect(create, &QPushButton::clicked, this, [this] {
    auto* dialog = new NewCaseDialog([this](const fs::path& dir) { OpenCase(dir); }, this);
    dialog->setAttribute(Qt::WA_DeleteOnClose);
    dialog->show();
  });
  connect(recent_, &QListWidget::itemDoubleClicked, this,
          [this](QListWidgetItem* item) { OpenCase(item->text().toStdString()); });
  QSettings settings;  // the application organisation (tests use their own)
  for (const QString& r : settings.value("recent_cases").toStringList()) {
    if (io::IsCaseFolder(r.toStdString())) recent_->addItem(r);  // a case moved or deleted is not offered
  }
  return w;
}

const std::vector<std::string>& MainWindow::RunAllStages() {
  static const std::vector<std::string> stages = {"prepare", "reconstruct", "annotate", "register"};
  return stages;
}

QWidget* MainWindow::MakeRunAll() {
  auto* box = new QGroupBox("Run all: Prepare, Reconstruct, Annotate (simulated on phantoms), Register");
  auto* grid = new QGridLayout(box);
  run_all_ = new QPushButton("Run all");
  run_all_->setObjectName("run-all");
  grid->addWidget(run_all_, 0, 0);
  run_all_status_ = new QLabel;
  run_all_status_->setObjectName("run-all-status");
  run_all_status_->setWordWrap(true);
  grid->addWidget(run_all_status_, 0, 1, 1, 2);
  int row = 1;
  for (const std::string& stage : RunAllStages()) {
    grid->addWidget(new QLabel(QString::fromStdString(stage)), row, 0);
    auto* bar = new QProgressBar;
    bar->setRange(0, 1000);
    bar->setValue(0);
    bar->setObjectName(QString::fromStdString("run-all-" + stage));
    grid->addWidget(bar, row, 1);
    auto* phase = new QLabel;
    phase->setMinimumWidth(320);
    grid->addWidget(phase, row, 2);
    run_all_bars_.push_back(bar);
    run_all_phases_.push_back(phase);
    ++row;
  }
  connect(run_all_, &QPushButton::clicked, this, [this] { RunAll(); });
  return box;
}

bool MainWindow::RunAll() {
  if (case_dir_.empty() || run_all_next_ >= 0) return false;
  for (auto* bar : run_all_bars_) bar->setValue(0);
  for (auto* phase : run_all_phases_) phase->clear();
  run_all_next_ = 0;
  run_all_->setEnabled(false);
  RunAllStart();
  return true;
}

void MainWindow::RunAllStart() {
  while (run_all_next_ >= 0 && run_all_next_ < static_cast<int>(RunAllStages().size())) {
    const std::string stage = RunAllStages()[run_all_next_];
    // Annotations the operator made are kept: Annotate runs only where there are none.
    if (stage == "annotate" && fs::exists(case_dir_ / "annotations" / "init.json")) {
      run_all_phases_[run_all_next_]->setText("kept the case's annotations");
      run_all_bars_[run_all_next_]->setValue(1000);
      ++run_all_next_;
      continue;
    }
    const std::string missing = StepMissing(stage);
    StagePage* page = Page(stage);
    if (!missing.empty() || !page->Run()) {
      run_all_status_->setText(QString::fromStdString("Stopped before " + stage + ": " +
                                                      (missing.empty() ? std::string("it is already running") : missing)));
      RunAllEnd();
      return;
    }
    run_all_status_->setText(QString::fromStdString("Running " + stage + "…"));
    return;
  }
  run_all_status_->setText("All stages done: review the registration in the Register step and Accept it.");
  RunAllEnd();
}

void MainWindow::RunAllEnd() {
  run_all_next_ = -1;
  run_all_->setEnabled(!case_dir_.empty());
}

void MainWindow::RunAllProgress(const std::string& stage, double f, const std::string& message) {
  if (run_all_next_ < 0 || RunAllStages()[run_all_next_] != stage) return;
  run_all_bars_[run_all_next_]->setValue(static_cast<int>(1000 * f));
  run_all_phases_[run_all_next_]->setText(QString::fromStdString(message));
}

void MainWindow::RunAllFinished(const std::string& stage, const pipeline::StageResult& r) {
  if (run_all_next_ < 0 || RunAllStages()[run_all_next_] != stage) return;
  run_all_phases_[run_all_next_]->setText(QString::fromStdString(std::string(pipeline::ToString(r.status)) + ": " + r.message));
  if (!r.ok()) {
    run_all_status_->setText(QString::fromStdString("Stopped: " + stage + " " + pipeline::ToString(r.status) + " — " + r.message));
    RunAllEnd();
    return;
  }
  run_all_bars_[run_all_next_]->setValue(1000);
  ++run_all_next_;
  RunAllStart();
}

void MainWindow::RememberRecent(const fs::path& dir) {
  QSettings settings;  // the application organisation (tests use their own)
  QStringList list = settings.value("recent_cases").toStringList();
  const QString d = QString::fromStdString(dir.string());
  list.removeAll(d);
  list.prepend(d);
  while (list.size() > 10) list.removeLast();
  settings.setValue("recent_cases", list);
  recent_->clear();
  for (const QString& r : list) {
    if (io::IsCaseFolder(r.toStdString())) recent_->addItem(r);
  }
}

bool MainWindow::OpenCase(const fs::path& dir) {
  const fs::path abs = fs::absolute(dir).lexically_normal();
  try {
    io::LoadCase(abs);
  } catch (const base::Error& e) {
    case_label_->setText(QString::fromStdString(std::string("Not a case: ") + e.what()));
    return false;
  }
  case_dir_ = abs;
  case_label_->setText(QString::fromStdString("Case: " + abs.string()));
  for (StagePage* p : stage_pages_) {
    if (p) p->SetCase(abs);
  }
  live_->SetCase(abs);
  replay_->SetCase(abs);
  RememberRecent(abs);
  Refresh();
  return true;
}

CalibrationDialog* MainWindow::OpenCalibration() {
  if (case_dir_.empty()) return nullptr;
  CalibrationDialog* dialog = nullptr;
  try {
    dialog = new CalibrationDialog(case_dir_, [this] { Refresh(); }, this);
  } catch (const base::Error& e) {
    QMessageBox::warning(this, "Calibration", QString::fromStdString(e.what()));
    return nullptr;
  }
  dialog->setAttribute(Qt::WA_DeleteOnClose);
  dialog->show();
  return dialog;
}

void MainWindow::Refresh() {
  if (calibrate_button_) calibrate_button_->setEnabled(!case_dir_.empty());
  if (!case_dir_.empty()) {
    // The summary (it opens the videos and meshes) and the stages' states (they hash their
    // inputs, the videos too) are read on a worker: after each stage of Run all they would
    // stall the event loop for tens of milliseconds.
    const fs::path c = case_dir_;
    InBackground<std::pair<std::string, std::vector<pipeline::StageState>>>(
        this, &stage_loads_, [c] { return std::make_pair(io::Describe(c).ToText(), pipeline::StageStates(c)); },
        [this](std::pair<std::string, std::vector<pipeline::StageState>> r, const std::string& error) {
          summary_->setPlainText(QString::fromStdString(error.empty() ? r.first : "cannot describe the case: " + error));
          ShowStageStates(r.second);
        });
  }
  for (std::size_t i = 0; i < Steps().size(); ++i) {
    const std::string name = Steps()[i].name;
    std::string missing;
    if (name == "case") {
      missing = "";
    } else if (case_dir_.empty()) {
      missing = "open a case first";
    } else if (name == "replay") {
      missing = "";  // the page says when the case has no session yet; a study file opens anyway
    } else {
      missing = pipeline::MissingInputs(name, case_dir_);
    }
    missing_[i] = missing;
    QListWidgetItem* item = steps_->item(static_cast<int>(i));
    const QString title = Steps()[i].title;
    item->setText(missing.empty() ? title : title + "\n  needs: " + QString::fromStdString(missing));
    item->setToolTip(QString::fromStdString(missing));
    item->setFlags(missing.empty() ? (Qt::ItemIsEnabled | Qt::ItemIsSelectable) : Qt::NoItemFlags);
    if (stage_pages_[i]) stage_pages_[i]->SetMissing(missing);
    if (name == "live") live_->SetMissing(missing);
  }
}

void MainWindow::ShowStageStates(const std::vector<pipeline::StageState>& states) {
  stages_->setRowCount(static_cast<int>(states.size()));
  for (int i = 0; i < static_cast<int>(states.size()); ++i) {
    const auto& s = states[i];
    auto cell = [&](int col, const QString& text, const QColor& colour = QColor()) {
      auto* item = new QTableWidgetItem(text);
      if (colour.isValid()) item->setForeground(colour);
      stages_->setItem(i, col, item);
    };
    cell(0, QString::fromStdString(s.stage));
    if (!s.error.empty()) {
      cell(1, QString::fromStdString("unreadable report: " + s.error), QColor("#c0392b"));
      continue;
    }
    if (!s.has_report) {
      cell(1, "not run", QColor("#7f8c99"));
      for (int col = 2; col < 5; ++col) cell(col, "");
      continue;
    }
    const QColor colour = s.status == "failed" ? QColor("#c0392b") : s.status == "warning" ? QColor("#b9770e") : QColor("#1e8449");
    cell(1, QString::fromStdString(s.status + ": " + s.message), colour);
    cell(2, QString("%1 s").arg(s.elapsed_s, 0, 'f', 1));
    QString warnings;
    for (const auto& w : s.warnings) warnings += (warnings.isEmpty() ? "" : "; ") + QString::fromStdString(w);
    cell(3, warnings.isEmpty() ? "none" : warnings, warnings.isEmpty() ? QColor() : QColor("#b9770e"));
    QString changed;
    for (const auto& f : s.changed_inputs) changed += (changed.isEmpty() ? "" : ", ") + QString::fromStdString(f);
    cell(4, changed.isEmpty() ? "up to date" : "STALE: " + changed, changed.isEmpty() ? QColor() : QColor("#c0392b"));
  }
  stages_->resizeColumnsToContents();
  stage_states_ = states;
}

bool MainWindow::ShowStep(const std::string& name) {
  const int i = StepIndex(name);
  if (i < 0 || !missing_[i].empty()) return false;
  steps_->setCurrentRow(i);
  return true;
}

bool MainWindow::ShowView(const std::string& step, const std::string& title) {
  StagePage* page = Page(step);
  if (!page) return false;
  for (int i = 0; i < page->views()->count(); ++i) {
    if (page->views()->tabText(i).compare(QString::fromStdString(title), Qt::CaseInsensitive) == 0) {
      page->views()->setCurrentIndex(i);
      return true;
    }
  }
  return false;
}

bool MainWindow::StepEnabled(const std::string& name) const {
  const int i = StepIndex(name);
  return i >= 0 && missing_[i].empty();
}

std::string MainWindow::StepMissing(const std::string& name) const {
  const int i = StepIndex(name);
  return i < 0 ? "unknown step" : missing_[i];
}

StagePage* MainWindow::Page(const std::string& name) const {
  const int i = StepIndex(name);
  return i < 0 ? nullptr : stage_pages_[i];
}

}  // namespace resectar::ui
