// The Case step's "New case from files…" wizard (issue 15): the same options and checks as
// `resectar new-case` (pipeline::RunNewCase), as a form generated from their declaration with a
// file chooser beside each path; Create runs on a worker and, when the case checks out, opens it.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>

#include <QDialog>

#include "core/base/option_set.h"
#include "core/pipeline/new_case.h"

class QLabel;
class QPushButton;

namespace resectar::ui {

class NewCaseDialog : public QDialog {
 public:
  // `created` receives the new case's folder.
  NewCaseDialog(std::function<void(const std::filesystem::path&)> created, QWidget* parent = nullptr);
  pipeline::NewCaseOptions& options() { return *options_; }
  // Runs the creation (on a worker; the dialog closes when it succeeds).
  void Create();
  QString message() const;

 private:
  std::unique_ptr<pipeline::NewCaseOptions> options_;
  std::unique_ptr<base::OptionSet> set_;
  std::function<void(const std::filesystem::path&)> created_;
  QLabel* status_ = nullptr;
  QPushButton* create_ = nullptr;
};

}  // namespace resectar::ui
