#include "ui/options_form.h"

#include <cmath>
#include <limits>

#include <QCheckBox>
#include <QComboBox>
#include <QDoubleSpinBox>
#include <QFormLayout>
#include <QHBoxLayout>
#include <QSignalBlocker>
#include <QSlider>
#include <QLabel>
#include <QLineEdit>
#include <QSpinBox>

#include "core/base/error.h"

namespace resectar::ui {

namespace {

QString Label(const base::OptionInfo& info) {
  // A negated flag is shown as its feature, checked = on ("organ-wireframe", not
  // "--no-organ-wireframe" checked).
  QString name = QString::fromStdString(info.negated ? info.name : info.Flag());
  if (!info.unit.empty() && info.type != base::OptionType::kFlag) name += " [" + QString::fromStdString(info.unit) + "]";
  return name;
}

double Clamp(double v, double lo) { return std::isfinite(v) ? v : lo; }

}  // namespace

OptionsForm::OptionsForm(base::OptionSet* set, std::function<void(const std::string&)> on_error, QWidget* parent)
    : QWidget(parent), set_(set), on_error_(on_error) {
  auto* layout = layout_ = new QFormLayout(this);
  layout->setFieldGrowthPolicy(QFormLayout::AllNonFixedFieldsGrow);
  // Every edit goes through the declaration; a refused value is reported, an accepted one clears it.
  auto guarded = [on_error](const std::function<void()>& store) {
    try {
      store();
      if (on_error) on_error("");
    } catch (const base::Error& e) {
      if (on_error) on_error(e.what());
    }
  };
  auto apply = [set, guarded](const std::string& name, const nlohmann::json& value) {
    guarded([&] { set->SetJson(name, value); });
  };
  auto apply_word = [set, guarded](const std::string& name, const std::string& word) {
    guarded([&] { set->SetWord(name, word); });
  };
  for (const base::OptionField& f : set->fields()) {
    const base::OptionInfo& info = f.info;
    const std::string name = info.name;
    const nlohmann::json value = f.get();
    QWidget* w = nullptr;
    switch (info.type) {
      case base::OptionType::kFlag: {
        auto* box = new QCheckBox;
        // A negated flag (--no-x) is shown as its feature: checked = on.
        box->setChecked(value.get<bool>());
        QObject::connect(box, &QCheckBox::toggled, [apply, name](bool on) { apply(name, on); });
        w = box;
        break;
      }
      case base::OptionType::kInt: {
        auto* spin = new QSpinBox;
        const double lo = Clamp(info.min, -1e9), hi = Clamp(info.max, 1e9);
        spin->setRange(static_cast<int>(std::max(lo, -2147483647.0)), static_cast<int>(std::min(hi, 2147483647.0)));
        if (!value.is_null()) spin->setValue(value.get<int>());
        QObject::connect(spin, QOverload<int>::of(&QSpinBox::valueChanged), [apply, name](int v) { apply(name, v); });
        w = spin;
        break;
      }
      case base::OptionType::kDouble: {
        if (info.nullable) {  // unset has a meaning: an empty field
          auto* edit = new QLineEdit(value.is_null() ? QString() : QString::number(value.get<double>()));
          edit->setPlaceholderText(QString::fromStdString("unset: " + info.null_meaning));
          QObject::connect(edit, &QLineEdit::editingFinished, [apply, apply_word, name, edit] {
            const std::string t = edit->text().trimmed().toStdString();
            if (t.empty()) apply(name, nullptr);
            else apply_word(name, t);
          });
          w = edit;
          break;
        }
        auto* spin = new QDoubleSpinBox;
        spin->setDecimals(4);
        spin->setRange(Clamp(info.min, -1e9), Clamp(info.max, 1e9));
        spin->setValue(value.get<double>());
        QObject::connect(spin, QOverload<double>::of(&QDoubleSpinBox::valueChanged), [apply, name](double v) { apply(name, v); });
        w = spin;
        if (info.min == 0.0 && info.max == 1.0) {  // a fraction (an opacity): a slider beside its value
          spin->setDecimals(2);
          spin->setSingleStep(0.05);
          auto* row = new QWidget;
          auto* h = new QHBoxLayout(row);
          h->setContentsMargins(0, 0, 0, 0);
          auto* slider = new QSlider(Qt::Horizontal);
          slider->setRange(0, 100);
          slider->setValue(static_cast<int>(std::lround(100 * spin->value())));
          slider->setObjectName(QString::fromStdString("slider-" + name));
          QObject::connect(slider, &QSlider::valueChanged, spin, [spin](int v) { spin->setValue(v / 100.0); });
          QObject::connect(spin, QOverload<double>::of(&QDoubleSpinBox::valueChanged), slider, [slider](double v) {
            const QSignalBlocker block(slider);
            slider->setValue(static_cast<int>(std::lround(100 * v)));
          });
          h->addWidget(slider, 1);
          h->addWidget(spin);
          spin->setObjectName(QString::fromStdString("option-" + name));
          spin->setToolTip(QString::fromStdString(info.HelpText()));
          w = row;
        }
        break;
      }
      case base::OptionType::kEnum: {
        auto* combo = new QComboBox;
        for (const auto& c : info.choices) combo->addItem(QString::fromStdString(c));
        if (value.is_string()) combo->setCurrentText(QString::fromStdString(value.get<std::string>()));
        QObject::connect(combo, &QComboBox::currentTextChanged,
                         [apply, name](const QString& t) { apply(name, t.toStdString()); });
        w = combo;
        break;
      }
      case base::OptionType::kPathList: {
        std::string text;
        for (const auto& v : value) text += (text.empty() ? "" : ";") + v.get<std::string>();
        auto* edit = new QLineEdit(QString::fromStdString(text));
        edit->setPlaceholderText("files, separated by ;");
        QObject::connect(edit, &QLineEdit::editingFinished,
                         [apply_word, name, edit] { apply_word(name, edit->text().toStdString()); });
        w = edit;
        break;
      }
      case base::OptionType::kIntList: {
        std::string text;
        for (const auto& v : value) text += (text.empty() ? "" : ",") + v.dump();
        auto* edit = new QLineEdit(QString::fromStdString(text));
        edit->setPlaceholderText("e.g. 0,30,60");
        QObject::connect(edit, &QLineEdit::editingFinished,
                         [apply_word, name, edit] { apply_word(name, edit->text().toStdString()); });
        w = edit;
        break;
      }
      default: {
        auto* edit = new QLineEdit(QString::fromStdString(value.is_string() ? value.get<std::string>() : ""));
        QObject::connect(edit, &QLineEdit::editingFinished,
                         [apply, name, edit] { apply(name, edit->text().toStdString()); });
        w = edit;
        break;
      }
    }
    w->setToolTip(QString::fromStdString(info.HelpText()));
    if (w->objectName().isEmpty()) w->setObjectName(QString::fromStdString("option-" + name));
    auto* label = new QLabel(Label(info));
    label->setToolTip(QString::fromStdString(info.HelpText()));
    layout->addRow(label, w);
  }
}

bool OptionsForm::SetChoices(const std::string& name, const std::vector<std::pair<std::string, QString>>& choices) {
  base::OptionField* f = set_->Find(name);
  if (!f || f->info.type != base::OptionType::kString) return false;
  auto* old = findChild<QWidget*>(QString::fromStdString("option-" + name));
  if (!old) return false;
  auto* combo = new QComboBox;
  const nlohmann::json value = f->get();
  const std::string current = value.is_string() ? value.get<std::string>() : "";
  for (const auto& [v, label] : choices) combo->addItem(label, QString::fromStdString(v));
  const int at = combo->findData(QString::fromStdString(current));
  if (at >= 0) combo->setCurrentIndex(at);
  combo->setObjectName(old->objectName());
  combo->setToolTip(old->toolTip());
  base::OptionSet* set = set_;
  auto on_error = on_error_;
  QObject::connect(combo, qOverload<int>(&QComboBox::currentIndexChanged), [set, on_error, combo, name](int) {
    try {
      set->SetJson(name, combo->currentData().toString().toStdString());
      if (on_error) on_error("");
    } catch (const base::Error& e) {
      if (on_error) on_error(e.what());
    }
  });
  delete layout_->replaceWidget(old, combo);
  delete old;
  return true;
}

}  // namespace resectar::ui
