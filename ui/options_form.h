// A form generated from an options struct's declaration (base::OptionSet, issue 8): one widget
// per declared option — a check box for flags, spin boxes with the declared range and unit,
// a slider beside the spin box for a fraction in [0, 1] (opacities), a combo box of the enum's
// spellings, a line edit for text, paths and lists — whose edits are
// written into the struct through the same OptionSet::SetJson the CLI and options files use, so
// a value the CLI would refuse is refused here with the same message.
#pragma once

#include <functional>
#include <string>
#include <utility>
#include <vector>

#include <QWidget>

#include "core/base/option_set.h"

class QFormLayout;

namespace resectar::ui {

class OptionsForm : public QWidget {
 public:
  // `set` must outlive the form; `on_error` receives the message of a refused value ("" clears).
  OptionsForm(base::OptionSet* set, std::function<void(const std::string&)> on_error, QWidget* parent = nullptr);
  // Offers a text option's values from a list (the case's ports): `choices` are (value, label)
  // pairs; the field becomes a combo box. False when there is no such text option.
  bool SetChoices(const std::string& name, const std::vector<std::pair<std::string, QString>>& choices);

 private:
  base::OptionSet* set_;
  QFormLayout* layout_;
  std::function<void(const std::string&)> on_error_;
};

}  // namespace resectar::ui
