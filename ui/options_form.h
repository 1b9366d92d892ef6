// A form generated from an options struct's declaration (base::OptionSet, issue 8): one widget
// per declared option — a check box for flags, spin boxes with the declared range and unit,
// a combo box of the enum's spellings, a line edit for text, paths and lists — whose edits are
// written into the struct through the same OptionSet::SetJson the CLI and options files use, so
// a value the CLI would refuse is refused here with the same message.
#pragma once

#include <functional>
#include <string>

#include <QWidget>

#include "core/base/option_set.h"

namespace resectar::ui {

class OptionsForm : public QWidget {
 public:
  // `set` must outlive the form; `on_error` receives the message of a refused value ("" clears).
  OptionsForm(base::OptionSet* set, std::function<void(const std::string&)> on_error, QWidget* parent = nullptr);
};

}  // namespace resectar::ui
