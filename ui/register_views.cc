// The Register step's views (step_views.h): the convergence plot, the check images as layers,
// the registered organ coloured by residual_mm, the per-term figures, and Accept.
#include <QCheckBox>
#include <QComboBox>
#include <QGroupBox>
#include <QHBoxLayout>
#include <QLabel>
#include <QPlainTextEdit>
#include <QPushButton>
#include <QVBoxLayout>
#include <nlohmann/json.hpp>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/pipeline/readiness.h"
#include "core/recon/reconstruct.h"
#include "core/reg/register_case.h"
#include "ui/convergence_plot.h"
#include "ui/background.h"
#include "ui/live_page.h"
#include "ui/stage_page.h"
#include "ui/step_views.h"
#include "ui/view3d.h"

namespace resectar::ui {

namespace {

using nlohmann::json;

// The check images of the registered keyframes, redrawn with the chosen layers.
class CheckView : public QWidget {
 public:
  CheckView() {
    setObjectName("check-view");
    auto* layout = new QVBoxLayout(this);
    auto* row = new QHBoxLayout;
    frames_ = new QComboBox;
    frames_->setObjectName("check-frame");
    row->addWidget(new QLabel("Keyframe:"));
    row->addWidget(frames_);
    const std::pair<const char*, bool reg::CheckLayers::*> layers[] = {
        {"registered organ", &reg::CheckLayers::organ}, {"rigid baseline", &reg::CheckLayers::rigid},
        {"tumours", &reg::CheckLayers::tumours},        {"strokes", &reg::CheckLayers::strokes},
        {"fragments", &reg::CheckLayers::fragments},    {"support", &reg::CheckLayers::support},
        {"legend", &reg::CheckLayers::legend}};
    for (const auto& [name, member] : layers) {
      auto* box = new QCheckBox(name);
      box->setObjectName(QString("layer-") + QString(name).replace(' ', '-'));
      box->setChecked(true);
      const auto m = member;
      connect(box, &QCheckBox::toggled, this, [this, m](bool on) {
        layers_.*m = on;
        Draw();
      });
      row->addWidget(box);
    }
    row->addStretch(1);
    layout->addLayout(row);
    note_ = new QLabel;
    note_->setWordWrap(true);
    layout->addWidget(note_);
    image_ = new FrameView;
    image_->setObjectName("check-image");
    layout->addWidget(image_, 1);
    connect(frames_, qOverload<int>(&QComboBox::currentIndexChanged), this, [this](int) { Draw(); });
  }
  void Load(const fs::path& case_dir) {
    case_dir_ = case_dir;
    frames_->blockSignals(true);
    frames_->clear();
    for (int f : reg::CheckFrames(case_dir)) frames_->addItem(QString("frame %1").arg(f), f);
    frames_->blockSignals(false);
    if (frames_->count() == 0) {
      image_->SetFrame(QImage());
      note_->setText("No registration yet: run Register.");
      return;
    }
    Draw();
  }
  const reg::CheckLayers& layers() const { return layers_; }
  FrameView* image() const { return image_; }
  int drawn() const { return drawn_; }  // check images shown so far

 private:
  // Rasterising four meshes at the keyframe's size takes ~90 ms: on a worker.
  void Draw() {
    if (frames_->count() == 0) return;
    const fs::path case_dir = case_dir_;
    const int frame = frames_->currentData().toInt();
    const reg::CheckLayers layers = layers_;
    InBackground<QImage>(
        this, &loads_, [case_dir, frame, layers] { return ToQImage(reg::DrawCheckImage(case_dir, frame, layers)); },
        [this](QImage img, const std::string& error) {
          image_->SetFrame(std::move(img));
          note_->setText(error.empty() ? "Green: the registered organ; blue: the rigid baseline; magenta: tumours; red: "
                                         "strokes; yellow: snapped contour fragments."
                                       : QString::fromStdString("Cannot draw the check image: " + error));
          ++drawn_;
        });
  }
  fs::path case_dir_;
  QComboBox* frames_;
  QLabel* note_;
  FrameView* image_;
  reg::CheckLayers layers_;
  LoadGeneration loads_;
  int drawn_ = 0;
};

// result.json's figures, per term, deformable against the rigid baseline.
QString Figures(const fs::path& case_dir) {
  json j, rigid;
  try {
    j = json::parse(base::ReadFileBytes(case_dir / "registration" / "result.json"));
    rigid = json::parse(base::ReadFileBytes(case_dir / "registration" / "rigid" / "result.json"));
  } catch (const std::exception& e) {
    return QString("No registration yet (%1).").arg(e.what());
  }
  const json r = j.value("result", json::object());
  QString t = QString("mode %1, preset %2, %3 levels, λ_contour %4, λ_internal %5\n\n")
                  .arg(QString::fromStdString(j.value("mode", std::string("?"))))
                  .arg(QString::fromStdString(j.value("preset", std::string("?"))))
                  .arg(j.value("levels", 0))
                  .arg(j.value("lambda_contour", 0.0))
                  .arg(j.value("lambda_internal", 0.0));
  auto state = [&](const json& s, const char* title) {
    const json e = s.value("energies", json::object()), res = s.value("residuals", json::object());
    t += QString("%1 (scale %2 mm per SfM unit):\n").arg(title).arg(s.value("scale_mm_per_sfm_unit", 0.0), 0, 'f', 3);
    t += QString("  E_point %1 mm    E_contour %2    E_internal %3 kPa·mm³\n")
             .arg(e.value("point", 0.0), 0, 'g', 4)
             .arg(e.value("contour", 0.0), 0, 'g', 4)
             .arg(e.value("internal", 0.0), 0, 'g', 4);
    t += QString("  cloud distance median %1 mm, p95 %2 mm, within 3 mm %3 %\n")
             .arg(res.value("point_median_mm", 0.0), 0, 'f', 3)
             .arg(res.value("point_p95_mm", 0.0), 0, 'f', 3)
             .arg(100.0 * res.value("point_inlier_fraction", 0.0), 0, 'f', 1);
    t += QString("  contour distance median %1 px, p95 %2 px\n")
             .arg(res.value("contour_median_px", 0.0), 0, 'f', 2)
             .arg(res.value("contour_p95_px", 0.0), 0, 'f', 2);
    if (s.contains("inverted_tets")) t += QString("  inverted tetrahedra %1\n").arg(s["inverted_tets"].get<int>());
  };
  state(r.is_object() && !r.empty() ? r : j, "Registered");
  state(rigid.value("result", rigid), "Rigid baseline");
  t += pipeline::RegistrationAccepted(case_dir) ? "\nAccepted: Live AR uses this registration.\n"
                                                : "\nNot accepted yet: review it, then Accept (or change the options and Run again).\n";
  return t;
}

// Through the initialisation keyframe's camera, in the reference frame (R, s·t): the side the
// laparoscope saw, where the residuals are. The overview stays when there is no such keyframe.
void LookFromInitKeyframe(View3D* view, const fs::path& case_dir) {
  try {
    const json j = json::parse(base::ReadFileBytes(case_dir / "registration" / "result.json"));
    const int frame = j.at("initialisation").at("frame").get<int>();
    const double scale = j.at("scale_mm_per_sfm_unit").get<double>();
    const recon::KeyframeCamera kc = recon::ReadKeyframeCamera(case_dir, Eigen::Matrix3d::Identity());
    for (const auto& k : recon::ReadKeyframes(case_dir)) {
      if (k.frame != frame) continue;
      Eigen::Isometry3d pose = k.camera_from_world;
      pose.translation() *= scale;
      view->LookFrom(pose, kc.K, static_cast<int>(std::lround(2 * kc.K(1, 2))));
    }
  } catch (const std::exception&) {
    // the overview it has
  }
}

void ShowResidual(View3D* view, QLabel* caption, const fs::path& case_dir) {
  view->Clear();
  try {
    view->AddSurfaceScalars(case_dir / "registration" / "organ.vtp", "residual_mm", 0.0, 3.0, "residual [mm]");
    for (std::size_t i = 0;; ++i) {
      const fs::path t = case_dir / "registration" / io::StructureFileName("tumour", i);
      if (!fs::exists(t)) break;
      view->AddSurface(t, QColor(200, 40, 220), 1.0);
    }
    caption->setText("The registered organ coloured by the mean distance of the cloud points nearest each vertex "
                     "(0–3 mm, grey: no point), tumours in magenta; reference frame, mm; seen from the initialisation "
                     "keyframe (r: back to it).");
  } catch (const std::exception& e) {
    caption->setText(QString("No registration to show: ") + e.what());
  }
  view->ResetCamera();
  LookFromInitKeyframe(view, case_dir);
  view->Render();
}


}  // namespace

void AddRegisterViews(StagePage* page, ConvergencePlot* plot, std::function<void()> accepted) {
  page->AddView("Convergence", plot, [page, plot] {
    if (!page->running()) plot->LoadCsv(page->case_dir() / "registration" / "iterations.csv");
  });
  auto* check = new CheckView;
  page->AddView("Check images", check, [page, check] { check->Load(page->case_dir()); });
  auto* view = new View3D;
  view->setObjectName("residual-view");
  view->on_double_click = [page] { page->ToggleMaximised(); };
  auto* caption = new QLabel;
  page->AddView("Residuals in 3D", CaptionedView(caption, view), [page, view, caption] { ShowResidual(view, caption, page->case_dir()); });
  auto* figures = new QPlainTextEdit;
  figures->setObjectName("figures");
  figures->setReadOnly(true);
  figures->setFont(QFont("Monospace", 10));
  page->AddView("Figures", figures, [page, figures] { figures->setPlainText(Figures(page->case_dir())); });

  auto* box = new QGroupBox("Review");
  auto* layout = new QVBoxLayout(box);
  auto* accept = new QPushButton("Accept registration");
  accept->setObjectName("accept");
  auto* status = new QLabel;
  status->setObjectName("accept-status");
  status->setWordWrap(true);
  layout->addWidget(accept);
  layout->addWidget(status);
  page->AddControls(box);
  auto refresh = [page, accept, status] {
    const bool has = fs::exists(page->case_dir() / "registration" / "result.json");
    const bool ok = has && pipeline::RegistrationAccepted(page->case_dir());
    accept->setEnabled(has && !ok && !page->running());
    status->setText(!has  ? "No registration yet."
                    : ok  ? "Accepted: Live AR uses this registration. Running again (Redo) replaces it and needs a new Accept."
                          : "Not accepted. Accept it for Live AR, or Redo: change the options and Run again.");
  };
  page->AddRefresher(refresh);
  QObject::connect(accept, &QPushButton::clicked, page, [page, refresh, accepted, figures] {
    try {
      pipeline::AcceptRegistration(page->case_dir());
    } catch (const std::exception& e) {
      figures->appendPlainText(QString("Cannot accept: ") + e.what());
    }
    refresh();
    figures->setPlainText(Figures(page->case_dir()));
    if (accepted) accepted();
  });
}

}  // namespace resectar::ui
