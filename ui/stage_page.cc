#include "ui/stage_page.h"

#include <QHBoxLayout>
#include <QPointer>
#include <QLabel>
#include <QPlainTextEdit>
#include <QProgressBar>
#include <QPushButton>
#include <QScrollArea>
#include <QThread>
#include <QVBoxLayout>

#include <QKeyEvent>
#include <QSplitter>
#include <QTabWidget>
#include <QElapsedTimer>
#include <QTimer>
#include <mutex>

#include "core/base/log.h"
#include "ui/options_form.h"

namespace resectar::ui {

// Log lines from whichever thread logs them, waiting for the GUI thread.
struct LogBuffer {
  std::mutex mutex;
  QStringList lines;
};

StagePage::StagePage(const QString& title, std::shared_ptr<base::OptionSet> options, StageRunner run, QWidget* parent)
    : QWidget(parent), options_(std::move(options)), run_(std::move(run)), log_buffer_(std::make_shared<LogBuffer>()) {
  auto* outer = new QHBoxLayout(this);
  outer->setContentsMargins(0, 0, 0, 0);
  auto* splitter = new QSplitter(Qt::Horizontal);
  outer->addWidget(splitter);
  auto* left = left_ = new QWidget;
  left->setMinimumWidth(380);
  auto* layout = new QVBoxLayout(left);
  auto* heading = new QLabel("<h2>" + title + "</h2>");
  layout->addWidget(heading);
  missing_label_ = new QLabel;
  missing_label_->setObjectName("missing");
  missing_label_->setStyleSheet("color: #c0392b; font-weight: bold;");
  missing_label_->setWordWrap(true);
  layout->addWidget(missing_label_);
  auto* scroll = new QScrollArea;
  scroll->setWidgetResizable(true);
  error_label_ = new QLabel;
  error_label_->setObjectName("option-error");
  error_label_->setStyleSheet("color: #c0392b;");
  form_ = new OptionsForm(options_.get(), [this](const std::string& e) { error_label_->setText(QString::fromStdString(e)); });
  scroll->setWidget(form_);
  layout->addWidget(scroll, 1);
  layout->addWidget(error_label_);
  auto* buttons = new QHBoxLayout;
  run_button_ = new QPushButton("Run " + title);
  run_button_->setObjectName("run");
  cancel_button_ = new QPushButton("Cancel");
  cancel_button_->setObjectName("cancel");
  cancel_button_->setEnabled(false);
  buttons->addWidget(run_button_);
  buttons->addWidget(cancel_button_);
  buttons->addStretch(1);
  layout->addLayout(buttons);
  controls_layout_ = new QVBoxLayout;
  layout->addLayout(controls_layout_);
  progress_ = new QProgressBar;
  progress_->setRange(0, 1000);
  progress_->setValue(0);
  layout->addWidget(progress_);
  phase_ = new QLabel;
  layout->addWidget(phase_);
  result_ = new QPlainTextEdit;
  result_->setObjectName("result");
  result_->setReadOnly(true);
  result_->setMaximumHeight(220);
  layout->addWidget(result_);
  splitter->addWidget(left);
  views_ = new QTabWidget;
  views_->setObjectName("views");
  log_ = new QPlainTextEdit;
  log_->setObjectName("log");
  log_->setReadOnly(true);
  log_->setMaximumBlockCount(20000);
  log_->setFont(QFont("Monospace", 9));
  views_->addTab(log_, "Log");
  splitter->addWidget(views_);
  connect(views_, &QTabWidget::currentChanged, this, [this](int) { RefreshShownView(); });
  splitter->setStretchFactor(0, 0);
  splitter->setStretchFactor(1, 1);
  splitter->setSizes({460, 1000});
  log_timer_ = new QTimer(this);
  log_timer_->setInterval(100);
  connect(log_timer_, &QTimer::timeout, this, [this] { FlushLog(); });
  connect(run_button_, &QPushButton::clicked, this, [this] { Run(); });
  connect(cancel_button_, &QPushButton::clicked, this, [this] { Cancel(); });
}

StagePage::~StagePage() {
  if (log_sink_ >= 0) base::RemoveLogSink(log_sink_);
  if (thread_) {
    cancel_.Cancel();
    thread_->wait();
    delete thread_;
  }
}

void StagePage::SetCase(const fs::path& case_dir) {
  case_dir_ = case_dir;
  RefreshViews();
}

void StagePage::AddView(const QString& title, QWidget* view, std::function<void()> refresh) {
  views_->insertTab(views_->count() - 1, view, title);
  views_->setCurrentIndex(0);
  if (refresh) view_refreshers_.push_back({view, std::move(refresh), true});
}

void StagePage::ToggleMaximised() {
  const bool maximise = !left_->isHidden();
  left_->setVisible(!maximise);
  if (on_maximised) on_maximised(maximise);
}

bool StagePage::maximised() const { return left_->isHidden(); }

void StagePage::AddControls(QWidget* controls) { controls_layout_->addWidget(controls); }

void StagePage::Guarded(const std::function<void()>& refresh) {
  try {
    QElapsedTimer t;
    t.start();
    refresh();
    if (qEnvironmentVariableIsSet("RESECTAR_GUI_TIMING")) qInfo("refresh %d ms", static_cast<int>(t.elapsed()));
  } catch (const std::exception& e) {  // a view that cannot show the case must not take the window down
    log_->appendPlainText(QString("error: a view cannot show the case: ") + e.what());
  }
}

void StagePage::RefreshViews() {
  if (case_dir_.empty()) return;
  for (const auto& r : refreshers_) Guarded(r);
  for (auto& v : view_refreshers_) v.dirty = true;
  RefreshShownView();
}

void StagePage::RefreshShownView() {
  if (case_dir_.empty() || !isVisible()) return;
  for (auto& v : view_refreshers_) {
    if (v.dirty && views_->currentWidget() == v.view) {
      v.dirty = false;
      Guarded(v.refresh);
    }
  }
}

// Esc cancels a run (a key no child widget took: it reaches the page).
void StagePage::keyPressEvent(QKeyEvent* event) {
  if (event->key() == Qt::Key_Escape && running()) {
    Cancel();
    event->accept();
    return;
  }
  QWidget::keyPressEvent(event);
}

void StagePage::showEvent(QShowEvent* event) {
  QWidget::showEvent(event);
  RefreshShownView();
}

void StagePage::FlushLog() {
  QStringList lines;
  {
    std::lock_guard<std::mutex> lock(log_buffer_->mutex);
    lines.swap(log_buffer_->lines);
  }
  if (!lines.isEmpty()) log_->appendPlainText(lines.join('\n'));
}

void StagePage::SetMissing(const std::string& missing) {
  missing_label_->setText(missing.empty() ? QString() : "Cannot run yet: " + QString::fromStdString(missing));
  run_button_->setEnabled(missing.empty() && !thread_);
}

bool StagePage::Run() {
  if (thread_ || case_dir_.empty() || !run_button_->isEnabled()) return false;
  cancel_ = base::CancellationToken();
  run_button_->setEnabled(false);
  cancel_button_->setEnabled(true);
  form_->setEnabled(false);  // the worker reads the options: no edits meanwhile
  progress_->setValue(0);
  result_->clear();
  log_->clear();
  // The stage's log lines, every level (COLMAP's own output is logged at debug level).
  std::weak_ptr<LogBuffer> buffer = log_buffer_;
  log_sink_ = base::AddLogSink(
      [buffer](base::LogLevel level, const std::string& message) {
        if (auto b = buffer.lock()) {
          std::lock_guard<std::mutex> lock(b->mutex);
          b->lines << QString::fromStdString(std::string(base::LogLevelName(level)) + " " + message);
        }
      },
      base::LogLevel::kDebug);
  log_timer_->start();
  const fs::path case_dir = case_dir_;
  const base::CancellationToken token = cancel_;
  StageRunner run = run_;
  QPointer<StagePage> self(this);
  thread_ = QThread::create([self, run, case_dir, token] {
    auto progress = [self](double f, const std::string& message) {
      QMetaObject::invokeMethod(
          self.data(),
          [self, f, message] {
            if (!self) return;
            self->progress_->setValue(static_cast<int>(1000 * f));
            self->phase_->setText(QString::fromStdString(message));
            if (self->on_progress) self->on_progress(f, message);
          },
          Qt::QueuedConnection);
    };
    pipeline::StageResult r = run(case_dir, progress, token);
    QMetaObject::invokeMethod(
        self.data(), [self, r = std::move(r)]() mutable { if (self) self->Finished(std::move(r)); },
        Qt::QueuedConnection);
  });
  thread_->start();
  return true;
}

void StagePage::Cancel() { cancel_.Cancel(); }

void StagePage::Finished(pipeline::StageResult r) {
  thread_->wait();
  delete thread_;
  thread_ = nullptr;
  base::RemoveLogSink(log_sink_);
  log_sink_ = -1;
  log_timer_->stop();
  FlushLog();
  cancel_button_->setEnabled(false);
  form_->setEnabled(true);
  run_button_->setEnabled(missing_label_->text().isEmpty());
  progress_->setValue(r.ok() ? 1000 : progress_->value());
  QString text = QString::fromStdString(std::string(pipeline::ToString(r.status)) + ": " + r.message) + "\n";
  for (const auto& line : r.summary) text += QString::fromStdString(line) + "\n";
  for (const auto& w : r.warnings) text += "warning: " + QString::fromStdString(w) + "\n";
  if (!r.report.empty()) text += "report " + QString::fromStdString(r.report.string()) + "\n";
  result_->setPlainText(text);
  last_ = std::make_unique<pipeline::StageResult>(std::move(r));
  RefreshViews();
  if (on_finished) on_finished(*last_);
}

}  // namespace resectar::ui
