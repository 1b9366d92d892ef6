#include "ui/new_case_dialog.h"

#include <QDialogButtonBox>
#include <QFileDialog>
#include <QFormLayout>
#include <QHBoxLayout>
#include <QLabel>
#include <QLineEdit>
#include <QPushButton>
#include <QScrollArea>
#include <QVBoxLayout>

#include "ui/background.h"
#include "ui/options_form.h"

namespace resectar::ui {

NewCaseDialog::NewCaseDialog(std::function<void(const std::filesystem::path&)> created, QWidget* parent)
    : QDialog(parent), options_(std::make_unique<pipeline::NewCaseOptions>()), set_(std::make_unique<base::OptionSet>("new-case")),
      created_(std::move(created)) {
  setWindowTitle("New case from files");
  setObjectName("new-case-dialog");
  options_->Declare(*set_);
  auto* layout = new QVBoxLayout(this);
  layout->addWidget(new QLabel("The segmented organ and tumours (surfaces, or a label volume with its labels' roles), the "
                               "laparoscope's calibration, the exploration and live videos (or a camera) and the measured "
                               "ports. Every file is checked before the case is written."));
  status_ = new QLabel;
  status_->setObjectName("new-case-status");
  status_->setWordWrap(true);
  auto* form = new OptionsForm(set_.get(), [this](const std::string& e) { status_->setText(QString::fromStdString(e)); });
  // A file chooser beside each path option.
  for (const auto& field : set_->fields()) {
    const base::OptionInfo& info = field.info;
    if (info.type != base::OptionType::kPath && info.type != base::OptionType::kPathList) continue;
    auto* edit = form->findChild<QLineEdit*>(QString::fromStdString("option-" + info.name));
    if (!edit) continue;
    auto* pick = new QPushButton("…");
    pick->setObjectName(QString::fromStdString("browse-" + info.name));
    pick->setMaximumWidth(30);
    auto* row = edit->parentWidget() ? qobject_cast<QFormLayout*>(edit->parentWidget()->layout()) : nullptr;
    if (row) {
      int r = -1;
      QFormLayout::ItemRole role;
      row->getWidgetPosition(edit, &r, &role);
      auto* holder = new QWidget;
      auto* h = new QHBoxLayout(holder);
      h->setContentsMargins(0, 0, 0, 0);
      row->removeWidget(edit);
      h->addWidget(edit, 1);
      h->addWidget(pick);
      row->setWidget(r, QFormLayout::FieldRole, holder);
    }
    const bool folder = info.name == "out";
    const bool many = info.type == base::OptionType::kPathList;
    connect(pick, &QPushButton::clicked, this, [this, edit, folder, many] {
      QString chosen;
      if (folder) {
        chosen = QFileDialog::getExistingDirectory(this, "The new case's folder (new or empty)");
      } else if (many) {
        chosen = QFileDialog::getOpenFileNames(this, "Files").join(";");
      } else {
        chosen = QFileDialog::getOpenFileName(this, "A file");
      }
      if (chosen.isEmpty()) return;
      edit->setText(chosen);
      emit edit->editingFinished();
    });
  }
  auto* scroll = new QScrollArea;
  scroll->setWidget(form);
  scroll->setWidgetResizable(true);
  layout->addWidget(scroll, 1);
  layout->addWidget(status_);
  auto* buttons = new QDialogButtonBox(QDialogButtonBox::Cancel);
  create_ = buttons->addButton("Create the case", QDialogButtonBox::AcceptRole);
  create_->setObjectName("create-case");
  connect(buttons, &QDialogButtonBox::rejected, this, &QDialog::reject);
  connect(create_, &QPushButton::clicked, this, [this] { Create(); });
  layout->addWidget(buttons);
  resize(760, 640);
}

QString NewCaseDialog::message() const { return status_->text(); }

void NewCaseDialog::Create() {
  create_->setEnabled(false);
  status_->setText("Checking the files and writing the case…");
  auto* loads = new LoadGeneration;
  const pipeline::NewCaseOptions options = *options_;
  InBackground<pipeline::StageResult>(
      this, loads, [options] { return pipeline::RunNewCase(options); },
      [this, loads](pipeline::StageResult r, const std::string& error) {
        delete loads;
        create_->setEnabled(true);
        if (!error.empty() || !r.ok()) {
          status_->setText(QString::fromStdString("Not created: " + (error.empty() ? r.message : error)));
          return;
        }
        QString text = QString::fromStdString(r.summary.empty() ? r.message : r.summary.front());
        for (const auto& w : r.warnings) text += QString::fromStdString("\nwarning: " + w);
        status_->setText(text);
        if (created_) created_(r.case_dir);
        accept();
      });
}

}  // namespace resectar::ui
