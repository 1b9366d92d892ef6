// The Prepare step's views (step_views.h): the model in 3D, the repair report, label-volume
// slices and the per-tumour margins.
#include <cmath>
#include <map>

#include <QComboBox>
#include <QDoubleSpinBox>
#include <QFormLayout>
#include <QGroupBox>
#include <QHBoxLayout>
#include <QLabel>
#include <QPainter>
#include <QPlainTextEdit>
#include <QPushButton>
#include <QSlider>
#include <QVBoxLayout>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/io/case_manifest.h"
#include "core/io/label_volume.h"
#include "core/io/video.h"
#include "ui/live_page.h"
#include "ui/stage_page.h"
#include "ui/step_views.h"
#include "ui/view3d.h"

namespace resectar::ui {

namespace {

using nlohmann::json;

json ReadJson(const fs::path& file) {
  return json::parse(base::ReadFileBytes(file));  // callers catch: a view says what it cannot read
}

// What the 3D view shows.
enum class ModelDisplay { kSurfaces, kFemWireframe, kFemTumourFraction, kFemQuality };

void ShowModel(View3D* view, QLabel* note, const fs::path& case_dir, ModelDisplay display) {
  view->Clear();
  try {
    const fs::path model = case_dir / "model";
    const json m = ReadJson(model / "model.json");
    view->SetAxes(m.value("space", std::string()));
    if (display == ModelDisplay::kSurfaces) {
      view->AddSurface(model / m["organ"]["surface"].get<std::string>(), QColor(205, 120, 100), 0.35);
      for (const auto& t : m["tumours"]) {
        view->AddSurface(model / t["surface"].get<std::string>(), QColor(200, 40, 220), 1.0);
        if (t.contains("margin")) view->AddSurface(model / t["margin"].get<std::string>(), QColor(250, 200, 60), 0.3);
      }
    } else if (display == ModelDisplay::kFemWireframe) {
      view->AddTetMesh(model / m["fem"]["file"].get<std::string>(), "", 0, 1, "");
    } else if (display == ModelDisplay::kFemTumourFraction) {
      view->AddTetMesh(model / m["fem"]["file"].get<std::string>(), "tumour_fraction", 0.0, 1.0, "tumour fraction");
    } else {
      view->AddTetMesh(model / m["fem"]["file"].get<std::string>(), "quality", 0.0, 1.0, "quality");
    }
    note->setText(QString("%1 — scanner frame (%2), mm").arg(QString::fromStdString((model / "model.json").string()),
                                                          QString::fromStdString(m.value("space", "unknown"))));
  } catch (const std::exception& e) {
    note->setText(QString("No model to show: ") + e.what());
  }
  view->ResetCamera();
  view->Render();
}

// The repair report: what prepare changed in each input surface, and the model's figures.
QString RepairReport(const fs::path& case_dir) {
  const fs::path file = case_dir / "model" / "model.json";
  json m;
  try {
    m = ReadJson(file);
  } catch (const std::exception& e) {
    return QString("No model yet (%1).").arg(e.what());
  }
  QString text;
  auto repairs = [&](const json& part, const std::string& title) {
    text += QString::fromStdString(title + " (" + part.value("source", std::string("?")) + "):\n");
    const json r = part.value("repairs", json::array());
    if (r.empty()) text += "  no repairs needed\n";
    for (const auto& line : r) text += "  - " + QString::fromStdString(line.is_string() ? line.get<std::string>() : line.dump()) + "\n";
    if (part.contains("volume_ml")) text += QString("  volume %1 ml\n").arg(part["volume_ml"].get<double>(), 0, 'f', 2);
  };
  repairs(m["organ"], "Organ");
  for (const auto& t : m.value("tumours", json::array())) {
    repairs(t, "Tumour " + t.value("name", std::string("?")));
    text += QString("  %1, margin %2 mm (%3 ml)\n")
                .arg(QString::fromStdString(t.value("position", std::string("?"))))
                .arg(t.value("margin_mm", 0.0))
                .arg(t.value("margin_volume_ml", 0.0), 0, 'f', 2);
  }
  if (m.contains("fem")) {
    const json mesher = m.value("mesher", json::object());
    std::string how = mesher.is_object() ? mesher.value("type", std::string("?")) : mesher.dump();
    if (mesher.is_object() && mesher.contains("spacing_mm")) how += ", " + mesher["spacing_mm"].dump() + " mm cells";
    text += QString("FEM: %1 nodes, %2 tetrahedra (mesher: %3)\n")
                .arg(m["fem"].value("nodes", 0))
                .arg(m["fem"].value("tets", 0))
                .arg(QString::fromStdString(how));
  }
  return text;
}

// Label-volume slices (axial, k) with each label filled at 35 % and outlined.
class SliceView : public QWidget {
 public:
  SliceView() {
    auto* layout = new QVBoxLayout(this);
    note_ = new QLabel;
    note_->setWordWrap(true);
    layout->addWidget(note_);
    image_ = new FrameView;
    layout->addWidget(image_, 1);
    slider_ = new QSlider(Qt::Horizontal);
    slider_->setObjectName("slice");
    layout->addWidget(slider_);
    slice_label_ = new QLabel;
    slice_label_->setObjectName("slice-label");
    layout->addWidget(slice_label_);
    connect(slider_, &QSlider::valueChanged, this, [this](int k) { ShowSlice(k); });
  }
  void Load(const fs::path& case_dir) {
    volume_.reset();
    try {
      const io::CaseManifest m = io::LoadCase(case_dir);
      if (m.label_volume.empty()) {
        note_->setText("The case's pre-operative model is given as surfaces, not a label volume: no slices.");
        image_->SetFrame(QImage());
        slider_->setEnabled(false);
        return;
      }
      volume_ = std::make_unique<io::LabelVolume>(io::ReadLabelVolume(case_dir / m.label_volume));
      labels_ = m.labels;
      note_->setText(QString::fromStdString(m.label_volume + ": " + std::to_string(volume_->size[0]) + "×" +
                                            std::to_string(volume_->size[1]) + "×" + std::to_string(volume_->size[2]) +
                                            " voxels (" + volume_->format + ")"));
      slider_->setEnabled(true);
      slider_->setRange(0, volume_->size[2] - 1);
      slider_->setValue(volume_->size[2] / 2);
      ShowSlice(slider_->value());
    } catch (const std::exception& e) {
      note_->setText(QString("Cannot show the label volume: ") + e.what());
      slider_->setEnabled(false);
    }
  }

 private:
  QColor Colour(std::int32_t label) const {
    const auto it = labels_.find(label);
    if (it != labels_.end() && it->second.role == "organ") return QColor(205, 120, 100);
    if (it != labels_.end() && it->second.role == "tumour") return QColor(200, 40, 220);
    return QColor::fromHsv((label * 67) % 360, 200, 230);
  }
  void ShowSlice(int k) {
    if (!volume_) return;
    const int nx = volume_->size[0], ny = volume_->size[1];
    QImage img(nx, ny, QImage::Format_RGB32);
    img.fill(QColor(20, 20, 24));
    std::map<std::int32_t, int> present;
    for (int j = 0; j < ny; ++j) {
      for (int i = 0; i < nx; ++i) {
        const std::int32_t l = volume_->at(i, j, k);
        if (l == 0) continue;
        ++present[l];
        const bool edge = i == 0 || j == 0 || i == nx - 1 || j == ny - 1 || volume_->at(i - 1, j, k) != l ||
                          volume_->at(i + 1, j, k) != l || volume_->at(i, j - 1, k) != l || volume_->at(i, j + 1, k) != l;
        const QColor c = Colour(l);
        img.setPixel(i, j, edge ? c.rgb() : QColor(c.red() * 35 / 100, c.green() * 35 / 100, c.blue() * 35 / 100).rgb());
      }
    }
    QString labels;
    for (const auto& [l, n] : present) {
      const auto it = labels_.find(l);
      labels += QString(labels.isEmpty() ? "" : ", ") +
                (it != labels_.end() ? QString::fromStdString(it->second.name) : QString("label %1").arg(l)) +
                QString(" (%1 voxels)").arg(n);
    }
    const Eigen::Vector3d centre = volume_->WorldFromIndex(Eigen::Vector3d(nx / 2.0, ny / 2.0, k));
    slice_label_->setText(QString("slice k = %1 of %2 (slice centre at %3, %4, %5 mm %6; i across, j down): %7")
                              .arg(k)
                              .arg(volume_->size[2])
                              .arg(centre.x(), 0, 'f', 1)
                              .arg(centre.y(), 0, 'f', 1)
                              .arg(centre.z(), 0, 'f', 1)
                              .arg(io::SpaceName(volume_->space))
                              .arg(labels.isEmpty() ? "background only" : labels));
    // Anisotropic voxels: scale rows so that a millimetre is as long along i as along j.
    const double aspect = volume_->spacing[1] / volume_->spacing[0];
    image_->SetFrame(img.scaled(nx, std::max(1, static_cast<int>(std::lround(ny * aspect)))));
  }

  QLabel* note_;
  FrameView* image_;
  QSlider* slider_;
  QLabel* slice_label_;
  std::unique_ptr<io::LabelVolume> volume_;
  std::map<int, io::LabelEntry> labels_;
};

// Per-tumour margin widths, saved to case.json (prepare then rebuilds the margins).
class MarginEditor : public QGroupBox {
 public:
  explicit MarginEditor(std::function<void()> edited) : QGroupBox("Safe margins"), edited_(std::move(edited)) {
    setObjectName("margins");
    auto* layout = new QVBoxLayout(this);
    form_ = new QFormLayout;
    layout->addLayout(form_);
    auto* row = new QHBoxLayout;
    save_ = new QPushButton("Save margins to case.json");
    save_->setObjectName("save-margins");
    row->addWidget(save_);
    row->addStretch(1);
    layout->addLayout(row);
    status_ = new QLabel;
    status_->setWordWrap(true);
    layout->addWidget(status_);
    connect(save_, &QPushButton::clicked, this, [this] { Save(); });
  }
  void Load(const fs::path& case_dir) {
    case_dir_ = case_dir;
    while (form_->rowCount() > 0) form_->removeRow(0);
    spins_.clear();
    try {
      const io::CaseManifest m = io::LoadCase(case_dir);
      for (const auto& t : m.tumours) {
        auto* spin = new QDoubleSpinBox;
        spin->setRange(0.5, 30.0);
        spin->setDecimals(1);
        spin->setSingleStep(0.5);
        spin->setSuffix(" mm");
        spin->setValue(t.margin_mm);
        spin->setObjectName(QString::fromStdString("margin-" + t.name));
        form_->addRow(QString::fromStdString(t.name), spin);
        spins_.push_back(spin);
      }
      save_->setEnabled(!spins_.empty());
      status_->setText(spins_.empty() ? "The case names no tumours." : "");
    } catch (const std::exception& e) {
      status_->setText(QString("Cannot read case.json: ") + e.what());
      save_->setEnabled(false);
    }
  }
  // Writes the widths into case.json (atomically, after validating it); the model is stale
  // until Prepare runs again.
  void Save() {
    try {
      io::CaseManifest m = io::LoadCase(case_dir_);
      if (m.tumours.size() != spins_.size()) throw base::FormatError((case_dir_ / "case.json").string(), "its tumours changed on disk; reopen the case");
      for (std::size_t i = 0; i < spins_.size(); ++i) m.tumours[i].margin_mm = spins_[i]->value();
      io::SaveCase(case_dir_, m);
      status_->setText("Saved to case.json: run Prepare to rebuild the margins.");
      if (edited_) edited_();
    } catch (const std::exception& e) {
      status_->setText(QString("Not saved: ") + e.what());
    }
  }

 private:
  std::function<void()> edited_;
  fs::path case_dir_;
  QFormLayout* form_;
  std::vector<QDoubleSpinBox*> spins_;
  QPushButton* save_;
  QLabel* status_;
};

}  // namespace

QImage VideoFrameAt(const fs::path& path, std::int64_t index) {
  if (!fs::exists(path)) return QImage();
  io::VideoReader video = io::VideoReader::OpenFile(path);
  const std::int64_t n = video.info().frame_count;
  const std::int64_t at = index < 0 || (n > 0 && index >= n) ? std::max<std::int64_t>(0, n - 1) : index;
  if (at > 0) video.Seek(at);
  cv::Mat img;
  return video.Read(&img) ? ToQImage(img) : QImage();
}

QWidget* CaptionedView(QLabel* caption, QWidget* view, QWidget* extra) {
  auto* w = new QWidget;
  auto* layout = new QVBoxLayout(w);
  layout->setContentsMargins(4, 4, 4, 4);
  auto* top = new QHBoxLayout;
  caption->setWordWrap(true);
  top->addWidget(caption, 1);
  if (extra) top->addWidget(extra);
  layout->addLayout(top);
  layout->addWidget(view, 1);
  return w;
}

void AddPrepareViews(StagePage* page, std::function<void()> case_edited) {
  auto* view = new View3D;
  view->setObjectName("model-view");
  auto* caption = new QLabel;
  auto* display = new QComboBox;
  display->setObjectName("model-display");
  display->addItems({"Organ, tumours and margins", "FEM wireframe", "FEM by tumour fraction", "FEM by quality"});
  auto show = [page, view, caption, display] {
    ShowModel(view, caption, page->case_dir(), static_cast<ModelDisplay>(display->currentIndex()));
  };
  QObject::connect(display, qOverload<int>(&QComboBox::currentIndexChanged), page, [show](int) { show(); });
  view->on_double_click = [page] { page->ToggleMaximised(); };
  page->AddView("Model", CaptionedView(caption, view, display), show);

  auto* report = new QPlainTextEdit;
  report->setObjectName("repair-report");
  report->setReadOnly(true);
  page->AddView("Repair report", report, [page, report] { report->setPlainText(RepairReport(page->case_dir())); });

  auto* slices = new SliceView;
  page->AddView("Label slices", slices, [page, slices] { slices->Load(page->case_dir()); });

  auto* margins = new MarginEditor(std::move(case_edited));
  page->AddControls(margins);
  page->AddRefresher([page, margins] { margins->Load(page->case_dir()); });
}

}  // namespace resectar::ui
