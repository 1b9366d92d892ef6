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

#include "ui/options_form.h"

namespace resectar::ui {

StagePage::StagePage(const QString& title, std::shared_ptr<base::OptionSet> options, StageRunner run, QWidget* parent)
    : QWidget(parent), options_(std::move(options)), run_(std::move(run)) {
  auto* layout = new QVBoxLayout(this);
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
  scroll->setWidget(new OptionsForm(options_.get(), [this](const std::string& e) {
    error_label_->setText(QString::fromStdString(e));
  }));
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
  connect(run_button_, &QPushButton::clicked, this, [this] { Run(); });
  connect(cancel_button_, &QPushButton::clicked, this, [this] { Cancel(); });
}

StagePage::~StagePage() {
  if (thread_) {
    cancel_.Cancel();
    thread_->wait();
    delete thread_;
  }
}

void StagePage::SetCase(const fs::path& case_dir) { case_dir_ = case_dir; }

void StagePage::SetMissing(const std::string& missing) {
  missing_label_->setText(missing.empty() ? QString() : "Cannot run yet: " + QString::fromStdString(missing));
  run_button_->setEnabled(missing.empty() && !thread_);
}

bool StagePage::Run() {
  if (thread_ || case_dir_.empty() || !run_button_->isEnabled()) return false;
  cancel_ = base::CancellationToken();
  run_button_->setEnabled(false);
  cancel_button_->setEnabled(true);
  progress_->setValue(0);
  result_->clear();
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
  cancel_button_->setEnabled(false);
  run_button_->setEnabled(missing_label_->text().isEmpty());
  progress_->setValue(r.ok() ? 1000 : progress_->value());
  QString text = QString::fromStdString(std::string(pipeline::ToString(r.status)) + ": " + r.message) + "\n";
  for (const auto& line : r.summary) text += QString::fromStdString(line) + "\n";
  for (const auto& w : r.warnings) text += "warning: " + QString::fromStdString(w) + "\n";
  if (!r.report.empty()) text += "report " + QString::fromStdString(r.report.string()) + "\n";
  result_->setPlainText(text);
  last_ = std::make_unique<pipeline::StageResult>(std::move(r));
  if (on_finished) on_finished(*last_);
}

}  // namespace resectar::ui
