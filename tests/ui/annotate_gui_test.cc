// The Annotate step's drawing tools (issue 15), on a copy of the README demo's keyframes (CTest
// gui_annotate sets RESECTAR_DEMO_CASE; under xvfb-run). Strokes, lassos and pairs are drawn
// with synthesised mouse and touch events at a known zoom and pan, saved through annotate's
// import, and read back from annotations/ with the validated readers.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>

#include <QApplication>
#include <QLabel>
#include <QLineEdit>
#include <QPushButton>
#include <QToolButton>
#include <QMouseEvent>
#include <QVTKOpenGLNativeWidget.h>
#include <QtTest/QtTest>
#include <nlohmann/json.hpp>

#include "core/base/file_util.h"
#include "core/io/annotations.h"
#include "core/io/case_manifest.h"
#include "core/io/mesh_io.h"
#include "core/io/point_cloud.h"
#include "core/io/ports.h"
#include "core/eval/evaluate.h"
#include "core/pipeline/ports_stage.h"
#include "core/pipeline/stages.h"
#include "core/reg/register_case.h"
#include <QComboBox>
#include <QTabWidget>
#include "ui/annotate_editor.h"
#include "ui/new_case_dialog.h"
#include "ui/gui.h"
#include "ui/view3d.h"

namespace fs = std::filesystem;
using resectar::ui::AnnotateEditor;
using resectar::ui::AnnotationCanvas;

namespace {

// The demo case's keyframes, dense cloud and pre-operative model, without its annotations.
fs::path FreshCase(const QTemporaryDir& tmp) {
  const QByteArray demo = qgetenv("RESECTAR_DEMO_CASE");
  const fs::path from = demo.toStdString(), to = fs::path(tmp.path().toStdString()) / "case";
  fs::create_directories(to / "cloud");
  for (const char* part : {"case.json", "ports.json", "calibration", "keyframes", "preop", "cloud/dense.ply"}) {
    fs::copy(from / part, to / part, fs::copy_options::recursive);
  }
  return to;
}

void Send(QWidget* w, QEvent::Type type, const QPointF& at, Qt::MouseButton button, Qt::MouseButtons buttons) {
  QMouseEvent e(type, at, w->mapToGlobal(at.toPoint()), button, buttons, Qt::NoModifier);
  QApplication::sendEvent(w, &e);
}

// A drag through widget points at `step_ms` per point (a person's pace when step_ms ≈ 15–25).
void Drag(QWidget* w, const std::vector<QPointF>& points, int step_ms = 0) {
  Send(w, QEvent::MouseButtonPress, points.front(), Qt::LeftButton, Qt::LeftButton);
  for (std::size_t i = 1; i < points.size(); ++i) {
    if (step_ms > 0) QTest::qWait(step_ms);
    Send(w, QEvent::MouseMove, points[i], Qt::NoButton, Qt::LeftButton);
  }
  Send(w, QEvent::MouseButtonRelease, points.back(), Qt::LeftButton, Qt::NoButton);
}

// Widget points of an image-space polyline under the canvas' view, computed here independently:
// the letterbox fit s0 = min(W/w, H/h), scale s = zoom·s0, the view's centre image point at the
// widget's centre (no y-flip in a Qt canvas).
std::vector<QPointF> ToWidget(const AnnotationCanvas* c, int w, int h, double zoom, const Eigen::Vector2d& centre,
                              const std::vector<Eigen::Vector2d>& image_points) {
  const double s = zoom * std::min(static_cast<double>(c->width()) / w, static_cast<double>(c->height()) / h);
  std::vector<QPointF> out;
  for (const auto& p : image_points) {
    out.emplace_back(c->width() / 2.0 + (p.x() - centre.x()) * s, c->height() / 2.0 + (p.y() - centre.y()) * s);
  }
  return out;
}

std::vector<Eigen::Vector2d> Line(const Eigen::Vector2d& a, const Eigen::Vector2d& b, int n) {
  std::vector<Eigen::Vector2d> out;
  for (int i = 0; i <= n; ++i) out.push_back(a + (b - a) * (static_cast<double>(i) / n));
  return out;
}

double PointTriangleDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  // Closest point by projecting onto the plane, else onto the edges.
  const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
  const Eigen::Vector3d q = p - n.dot(p - a) * n;
  const double d0 = (b - a).cross(q - a).dot(n), d1 = (c - b).cross(q - b).dot(n), d2 = (a - c).cross(q - c).dot(n);
  if (d0 >= 0 && d1 >= 0 && d2 >= 0) return std::abs(n.dot(p - a));
  auto seg = [&](const Eigen::Vector3d& u, const Eigen::Vector3d& v) {
    const double t = std::clamp((p - u).dot(v - u) / (v - u).squaredNorm(), 0.0, 1.0);
    return (u + t * (v - u) - p).norm();
  };
  return std::min({seg(a, b), seg(b, c), seg(c, a)});
}

}  // namespace

class AnnotateGuiTest : public QObject {
  Q_OBJECT

  QTemporaryDir tmp_;
  fs::path case_;
  std::unique_ptr<AnnotateEditor> editor_;
  int reference_ = 0;
  int w_ = 0, h_ = 0;

 private slots:
  void init() {
    if (qgetenv("RESECTAR_DEMO_CASE").isEmpty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_annotate test sets it)");
    fs::remove_all(fs::path(tmp_.path().toStdString()) / "case");
    case_ = FreshCase(tmp_);
    editor_ = std::make_unique<AnnotateEditor>();
    editor_->resize(1500, 800);
    editor_->show();
    QVERIFY(QTest::qWaitForWindowExposed(editor_.get()));
    editor_->Load(case_);
    reference_ = resectar::io::ReadPorts(case_ / "ports.json").frame;
    QVERIFY(editor_->ShowKeyframe(reference_));
    QCoreApplication::processEvents();
    const auto ctx = resectar::io::CaseAnnotationContext(case_);
    w_ = ctx.width;
    h_ = ctx.height;
  }
  void cleanup() { editor_.reset(); }

  void StrokeLandsWhereItWasDrawnMouseAndTouch() {
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre(600, 300);
    c->SetView(2.0, centre);
    const auto image = Line({560, 280}, {640, 330}, 40);
    Drag(c, ToWidget(c, w_, h_, 2.0, centre, image));
    // The same on another keyframe by touch, at another zoom and pan.
    const auto frames = resectar::io::CaseAnnotationContext(case_).keyframes;
    const int other = *std::next(frames.begin());
    QVERIFY(other != reference_);
    QVERIFY(editor_->ShowKeyframe(other));
    const Eigen::Vector2d centre2(500, 420);
    c->SetView(1.5, centre2);
    const auto image2 = Line({450, 400}, {520, 470}, 30);
    const auto touch = ToWidget(c, w_, h_, 1.5, centre2, image2);
    QTouchDevice* device = QTest::createTouchDevice();
    QTest::touchEvent(c, device).press(0, touch.front().toPoint(), static_cast<QWidget*>(c));
    for (std::size_t i = 1; i < touch.size(); ++i) QTest::touchEvent(c, device).move(0, touch[i].toPoint(), static_cast<QWidget*>(c));
    QTest::touchEvent(c, device).release(0, touch.back().toPoint(), static_cast<QWidget*>(c));
    { const std::string why = editor_->Save(); QVERIFY2(why.empty(), why.c_str()); }
    const auto contours = resectar::io::ReadContours(case_ / "annotations" / "contours.json", resectar::io::CaseAnnotationContext(case_));
    QCOMPARE(static_cast<int>(contours.keyframes.size()), 2);
    for (const auto& k : contours.keyframes) {
      const auto& expect = k.frame == reference_ ? image : image2;
      QCOMPARE(static_cast<int>(k.strokes.size()), 1);
      const auto& s = k.strokes[0];
      // Within 1 px: the widget points were rounded to whole widget pixels (≤ 0.5 / scale).
      QVERIFY2((s.front() - expect.front()).norm() < 1.0, qPrintable(QString("first %1,%2").arg(s.front().x()).arg(s.front().y())));
      QVERIFY2((s.back() - expect.back()).norm() < 1.0, qPrintable(QString("last %1,%2").arg(s.back().x()).arg(s.back().y())));
      QVERIFY(k.fragments.size() == 1 && k.fragments[0].size() >= 2);  // snapped on release
    }
    // Two fingers zoom: spreading them doubles the zoom.
    const double before = c->zoom();
    const QPoint mid(c->width() / 2, c->height() / 2);
    QTest::touchEvent(c, device).press(0, mid - QPoint(40, 0), static_cast<QWidget*>(c)).press(1, mid + QPoint(40, 0), static_cast<QWidget*>(c));
    QTest::touchEvent(c, device).move(0, mid - QPoint(80, 0), static_cast<QWidget*>(c)).move(1, mid + QPoint(80, 0), static_cast<QWidget*>(c));
    QTest::touchEvent(c, device).release(0, mid - QPoint(80, 0), static_cast<QWidget*>(c)).release(1, mid + QPoint(80, 0), static_cast<QWidget*>(c));
    QVERIFY2(std::abs(c->zoom() / before - 2.0) < 0.05, qPrintable(QString::number(c->zoom() / before)));
  }

  void LassoAndPairsLandInCropAndInit() {
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    c->SetView(1.0, centre);
    // A lasso: a rough circle.
    std::vector<Eigen::Vector2d> loop;
    for (int i = 0; i < 36; ++i) loop.push_back(centre + Eigen::Vector2d(300 * std::cos(i * M_PI / 18), 250 * std::sin(i * M_PI / 18)));
    editor_->findChild<QToolButton*>("tool-lasso")->click();
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, loop));
    // Four pairs: a click on the keyframe, then one on the model.
    editor_->findChild<QToolButton*>("tool-pair")->click();
    resectar::ui::View3D* model = editor_->model_view();
    auto* vtk = model->findChild<QVTKOpenGLNativeWidget*>();
    QVERIFY(vtk);
    const resectar::io::CaseManifest m = resectar::io::LoadCase(case_);
    const auto organ = resectar::io::ReadMesh(case_ / m.organ).mesh;
    const QPoint model_centre(vtk->width() / 2, vtk->height() / 2);
    const QPoint offsets[4] = {{-25, -10}, {30, -15}, {20, 25}, {-30, 20}};
    const Eigen::Vector2d pixels[4] = {{500, 300}, {760, 280}, {720, 460}, {520, 470}};
    std::vector<Eigen::Vector3d> picked;
    for (int i = 0; i < 4; ++i) {
      const QPointF at = ToWidget(c, w_, h_, 1.0, centre, {pixels[i]})[0];
      Send(c, QEvent::MouseButtonPress, at, Qt::LeftButton, Qt::LeftButton);
      Send(c, QEvent::MouseButtonRelease, at, Qt::LeftButton, Qt::NoButton);
      QVERIFY(c->doc().pending.has_value());
      const QPoint click = model_centre + offsets[i];
      QTest::mouseClick(vtk, Qt::LeftButton, Qt::NoModifier, click);
      QCoreApplication::processEvents();
      QVERIFY2(!c->doc().pending.has_value(), "the pick on the model did not complete the pair");
      const Eigen::Vector3d X = c->doc().pairs.back().model_mm;
      picked.push_back(X);
      // The pick is the surface point under the cursor: on the surface and projecting there.
      double d = 1e9;
      for (Eigen::Index f = 0; f < organ.F.rows(); ++f) {
        d = std::min(d, PointTriangleDistance(X, organ.V.row(organ.F(f, 0)), organ.V.row(organ.F(f, 1)), organ.V.row(organ.F(f, 2))));
      }
      QVERIFY2(d < 0.5, qPrintable(QString("pick %1 is %2 mm off the surface").arg(i).arg(d)));
      QVERIFY((model->ProjectToWidget(X) - click).manhattanLength() <= 2);
    }
    QCOMPARE(static_cast<int>(editor_->residuals().size()), 4);  // PnP residuals shown from 4 pairs
    { const std::string why = editor_->Save(); QVERIFY2(why.empty(), why.c_str()); }
    const auto ctx = resectar::io::CaseAnnotationContext(case_);
    const auto crop = resectar::io::ReadCrop(case_ / "annotations" / "crop.json", ctx);
    QCOMPARE(static_cast<int>(crop.lassos.size()), 1);
    QCOMPARE(crop.lassos[0].frame, reference_);
    QVERIFY((crop.lassos[0].polygon.front() - loop.front()).norm() < 1.0);
    const auto init = resectar::io::ReadInit(case_ / "annotations" / "init.json", ctx);
    QCOMPARE(init.frame, reference_);
    QCOMPARE(static_cast<int>(init.pairs.size()), 4);
    for (int i = 0; i < 4; ++i) {
      QVERIFY((init.pairs[i].pixel - pixels[i]).norm() < 1.0);
      QVERIFY((init.pairs[i].model_mm - picked[i]).norm() < 1e-3);  // init.json keeps 1 µm
    }
  }

  void UndoRedoRoundTrip() {
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    c->SetView(1.0, centre);
    const resectar::ui::AnnotationDoc empty = c->doc();
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, Line({400, 300}, {500, 360}, 20)));
    const resectar::ui::AnnotationDoc one = c->doc();
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, Line({700, 300}, {760, 420}, 20)));
    const resectar::ui::AnnotationDoc two = c->doc();
    QVERIFY(!(one == two));
    c->setFocus();
    QTest::keyClick(c, Qt::Key_Z, Qt::ControlModifier);
    QVERIFY(c->doc() == one);
    QTest::keyClick(c, Qt::Key_Z, Qt::ControlModifier);
    QVERIFY(c->doc() == empty);
    QTest::keyClick(c, Qt::Key_Z, Qt::ControlModifier | Qt::ShiftModifier);
    QTest::keyClick(c, Qt::Key_Z, Qt::ControlModifier | Qt::ShiftModifier);
    QVERIFY(c->doc() == two);
    // The eraser removes the stroke under it, and that too is undone.
    editor_->findChild<QToolButton*>("tool-erase")->click();
    const QPointF on = ToWidget(c, w_, h_, 1.0, centre, {Eigen::Vector2d(450, 330)})[0];
    Send(c, QEvent::MouseButtonPress, on, Qt::LeftButton, Qt::LeftButton);
    Send(c, QEvent::MouseButtonRelease, on, Qt::LeftButton, Qt::NoButton);
    QCOMPARE(static_cast<int>(c->doc().strokes.at(reference_).size()), 1);
    c->Undo();
    QVERIFY(c->doc() == two);
    // Esc drops a stroke being drawn.
    editor_->findChild<QToolButton*>("tool-stroke")->click();
    const auto pts = ToWidget(c, w_, h_, 1.0, centre, Line({300, 200}, {360, 260}, 10));
    Send(c, QEvent::MouseButtonPress, pts[0], Qt::LeftButton, Qt::LeftButton);
    for (const auto& p : pts) Send(c, QEvent::MouseMove, p, Qt::NoButton, Qt::LeftButton);
    QTest::keyClick(c, Qt::Key_Escape);
    Send(c, QEvent::MouseButtonRelease, pts.back(), Qt::LeftButton, Qt::NoButton);
    QVERIFY(c->doc() == two);
  }

  void ACrossingLassoIsFlaggedAndNotSaved() {
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    c->SetView(1.0, centre);
    editor_->findChild<QToolButton*>("tool-lasso")->click();
    // A figure eight.
    std::vector<Eigen::Vector2d> eight;
    for (int i = 0; i < 40; ++i) {
      const double t = (i + 0.5) * 2 * M_PI / 40;  // the crossing falls inside two segments
      eight.push_back(centre + Eigen::Vector2d(250 * std::sin(t), 150 * std::sin(t) * std::cos(t)));
    }
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, eight));
    QVERIFY(AnnotationCanvas::LassoIsBad(c->doc().lassos.at(reference_)));
    const std::string why = editor_->Save();
    QVERIFY2(why.find("crosses itself") != std::string::npos, why.c_str());
    QVERIFY(!fs::exists(case_ / "annotations" / "crop.json"));
    QVERIFY(editor_->findChild<QLabel*>("annotate-status")->text().contains("crosses itself"));
  }

  // The sample's workload at a person's pace — 4 keyframes of 3 strokes (25 points, 20 ms apart,
  // 0.5 s between strokes), 6 pairs (1 s to find each point in each view) and a lasso — timed.
  // Reported, not asserted (a wall clock): the issue asks for under 2 minutes.
  void TheSampleWorkloadAtAHumanPace() {
    AnnotationCanvas* c = editor_->canvas();
    const auto t0 = std::chrono::steady_clock::now();
    const auto ctx = resectar::io::CaseAnnotationContext(case_);
    std::vector<int> frames(ctx.keyframes.begin(), ctx.keyframes.end());
    frames.resize(std::min<std::size_t>(4, frames.size()));
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    for (int f : frames) {
      QVERIFY(editor_->ShowKeyframe(f));
      c->SetView(1.0, centre);
      for (int s = 0; s < 3; ++s) {
        const Eigen::Vector2d a(300 + 200 * s, 200 + 40 * s), b(380 + 200 * s, 480 - 30 * s);
        Drag(c, ToWidget(c, w_, h_, 1.0, centre, Line(a, b, 25)), 20);
        QTest::qWait(500);
      }
    }
    QVERIFY(editor_->ShowKeyframe(reference_));
    editor_->findChild<QToolButton*>("tool-pair")->click();
    auto* vtk = editor_->model_view()->findChild<QVTKOpenGLNativeWidget*>();
    for (int i = 0; i < 6; ++i) {
      QTest::qWait(1000);
      const QPointF at = ToWidget(c, w_, h_, 1.0, centre, {Eigen::Vector2d(450 + 60 * i, 300 + 25 * (i % 3))})[0];
      Send(c, QEvent::MouseButtonPress, at, Qt::LeftButton, Qt::LeftButton);
      Send(c, QEvent::MouseButtonRelease, at, Qt::LeftButton, Qt::NoButton);
      QTest::qWait(1000);
      // Near the model's centre, where the organ fills the view (the pairs test's offsets).
      const QPoint offsets[6] = {{-30, -10}, {-15, 12}, {0, -12}, {15, 12}, {30, -8}, {5, 22}};
      QTest::mouseClick(vtk, Qt::LeftButton, Qt::NoModifier, QPoint(vtk->width() / 2, vtk->height() / 2) + offsets[i]);
      QCoreApplication::processEvents();
      QVERIFY2(!c->doc().pending.has_value(), qPrintable(QString("pick %1 missed the model").arg(i)));
    }
    editor_->findChild<QToolButton*>("tool-lasso")->click();
    std::vector<Eigen::Vector2d> loop;
    for (int i = 0; i < 30; ++i) loop.push_back(centre + Eigen::Vector2d(320 * std::cos(i * M_PI / 15), 260 * std::sin(i * M_PI / 15)));
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, loop), 20);
    { const std::string why = editor_->Save(); QVERIFY2(why.empty(), why.c_str()); }
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::vector<double> per;
    for (const auto& [f, s] : c->stroke_seconds()) per.push_back(s);
    std::sort(per.begin(), per.end());
    QCOMPARE(static_cast<int>(per.size()), static_cast<int>(frames.size()));
    std::printf("annotate workload: strokes %.1f s per keyframe (median of %zu, snapping included), the whole sample "
                "workload (12 strokes, 6 pairs, a lasso, saved) %.1f s\n",
                per[per.size() / 2], per.size(), total);
    QCOMPARE(static_cast<int>(resectar::io::ReadInit(case_ / "annotations" / "init.json", resectar::io::CaseAnnotationContext(case_)).pairs.size()), 6);
  }
  // A validation error is shown beside the item it concerns: three pairs are refused by
  // init.json's reader, the message under the pairs' table; four pairs clear it.
  void ASaveErrorIsShownBesideItsItem() {
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    c->SetView(1.0, centre);
    editor_->findChild<QToolButton*>("tool-pair")->click();
    const Eigen::Vector2d pixels[4] = {{500, 300}, {760, 280}, {720, 460}, {520, 470}};
    const Eigen::Vector3d models[4] = {{0, 0, 0}, {30, 0, 0}, {30, 20, 5}, {0, 20, 10}};
    auto pair = [&](int i) {
      const QPointF at = ToWidget(c, w_, h_, 1.0, centre, {pixels[i]})[0];
      Send(c, QEvent::MouseButtonPress, at, Qt::LeftButton, Qt::LeftButton);
      Send(c, QEvent::MouseButtonRelease, at, Qt::LeftButton, Qt::NoButton);
      editor_->PickModelPoint(models[i]);
    };
    for (int i = 0; i < 3; ++i) pair(i);
    const std::string why = editor_->Save();
    QVERIFY2(why.find("at least 4") != std::string::npos, why.c_str());
    auto* beside = editor_->findChild<QLabel*>("pairs-error");
    QVERIFY(beside && beside->isVisibleTo(editor_.get()));
    QVERIFY2(beside->text().contains("at least 4"), qPrintable(beside->text()));
    QVERIFY(!fs::exists(case_ / "annotations" / "init.json"));
    pair(3);
    { const std::string ok = editor_->Save(); QVERIFY2(ok.empty(), ok.c_str()); }
    QVERIFY(!beside->isVisibleTo(editor_.get()));
  }

  // Ports from shafts drawn with the Shaft tool (issue 15): make_shafts.py projects a tool pivoting
  // about each TRUE port into the keyframes with their true poses (1 px click noise); each edge
  // is dragged on the canvas at a zoom and pan, Estimate runs `ports --shafts` through the SfM
  // poses and the registration's scale. The same tolerance as the CLI test: within 10 mm of the
  // true port and 4σ + 3 mm of its stated uncertainty; the edges land in shafts.json within 1 px.
  void ShaftsDrawnInKeyframesEstimateThePorts() {
    const fs::path demo = qgetenv("RESECTAR_DEMO_CASE").toStdString();
    const QByteArray script = qgetenv("RESECTAR_SHAFTS_SCRIPT");
    if (script.isEmpty()) QSKIP("RESECTAR_SHAFTS_SCRIPT is not set (the gui_annotate test sets it)");
    fs::create_directories(case_ / "registration");
    fs::create_directories(case_ / "ground_truth");
    fs::copy(demo / "registration" / "result.json", case_ / "registration" / "result.json");
    fs::copy(demo / "ground_truth" / "exploration_camera_from_scene.csv", case_ / "ground_truth" / "exploration_camera_from_scene.csv");
    const fs::path marks_file = fs::path(tmp_.path().toStdString()) / "shafts_truth.json";
    const std::string cmd = "python3 '" + script.toStdString() + "' '" + case_.string() + "' '" + marks_file.string() + "'";
    QCOMPARE(std::system(cmd.c_str()), 0);
    const auto truth = resectar::io::ReadPorts(case_ / "ports.json");
    const auto marked = resectar::pipeline::ReadShafts(marks_file, w_, h_);
    editor_->Load(case_);
    AnnotationCanvas* c = editor_->canvas();
    auto* port = editor_->findChild<QComboBox*>("shaft-port");
    QVERIFY(port);
    editor_->findChild<QToolButton*>("tool-shaft")->click();
    int views = 0;
    for (const auto& mp : marked) {
      port->setCurrentText(QString::fromStdString(mp.name));
      for (const auto& mark : mp.marks) {
        QVERIFY(editor_->ShowKeyframe(mark.frame));
        const Eigen::Vector2d mid = (mark.edge_a[0] + mark.edge_b[1]) / 2;
        c->SetView(1.5, mid);  // zoomed on the shaft
        for (const auto& edge : {mark.edge_a, mark.edge_b}) Drag(c, ToWidget(c, w_, h_, 1.5, mid, Line(edge[0], edge[1], 8)));
        ++views;
      }
    }
    QCOMPARE(static_cast<int>(c->doc().shafts.size()), views);
    if (!qgetenv("RESECTAR_SCREENSHOT_DIR").isEmpty()) editor_->grab().save(qgetenv("RESECTAR_SCREENSHOT_DIR") + "/draw_shafts.png");
    editor_->findChild<QPushButton*>("estimate-ports")->click();
    const QString status = editor_->findChild<QLabel*>("annotate-status")->text();
    QVERIFY2(status.startsWith("Ports estimated"), qPrintable(status));
    const auto saved = resectar::pipeline::ReadShafts(case_ / "annotations" / "shafts.json", w_, h_);
    QCOMPARE(saved.size(), marked.size());
    for (std::size_t i = 0; i < saved.size(); ++i) {
      QCOMPARE(saved[i].marks.size(), marked[i].marks.size());
      for (std::size_t k = 0; k < saved[i].marks.size(); ++k) {
        QVERIFY((saved[i].marks[k].edge_a[0] - marked[i].marks[k].edge_a[0]).norm() < 1.0);
        QVERIFY((saved[i].marks[k].edge_b[1] - marked[i].marks[k].edge_b[1]).norm() < 1.0);
      }
    }
    const auto est = resectar::io::ReadPorts(case_ / "ports.json");
    QCOMPARE(est.frame, truth.frame);
    const auto j = nlohmann::json::parse(resectar::base::ReadFileBytes(case_ / "ports.json"));
    for (std::size_t i = 0; i < est.ports.size(); ++i) {
      const auto t = std::find_if(truth.ports.begin(), truth.ports.end(), [&](const auto& p) { return p.name == est.ports[i].name; });
      QVERIFY(t != truth.ports.end());
      const double d = (t->position - est.ports[i].position).norm();
      const double sigma = j["ports"][i]["sigma_mm"][0].get<double>();
      std::printf("GUI shafts: port %s %.2f mm from the true port (stated 1-sigma %.2f mm)\n", est.ports[i].name.c_str(), d, sigma);
      QVERIFY2(d < 10.0 && d < 4 * sigma + 3.0, qPrintable(QString("port %1: %2 mm off").arg(est.ports[i].name.c_str()).arg(d)));
    }
    // The shafts are back after a reload (from annotations/shafts.json).
    editor_->Load(case_);
    QCOMPARE(static_cast<int>(editor_->canvas()->doc().shafts.size()), views);
  }

  // A shafts.json that does not read is never lost: the next save keeps it aside, byte for byte.
  void AnUnreadableShaftsFileIsKeptAside() {
    fs::create_directories(case_ / "annotations");
    const std::string bad = R"({"schema_version": 1, "ports": [{"name": "left", "shafts": [{"frame": 0}]}]})";
    resectar::base::WriteFileAtomic(case_ / "annotations" / "shafts.json", bad);
    editor_->Load(case_);
    QVERIFY(editor_->findChild<QLabel*>("annotate-status")->text().contains("shafts do not read"));
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    c->SetView(1.0, centre);
    editor_->findChild<QToolButton*>("tool-shaft")->click();
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, Line({400, 200}, {600, 400}, 4)));
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, Line({430, 180}, {630, 380}, 4)));
    QCOMPARE(static_cast<int>(c->doc().shafts.size()), 1);
    editor_->Save();
    QCOMPARE(QString::fromStdString(resectar::base::ReadFileBytes(case_ / "annotations" / "shafts.unreadable.json")), QString::fromStdString(bad));
    QCOMPARE(static_cast<int>(resectar::pipeline::ReadShafts(case_ / "annotations" / "shafts.json", w_, h_).size()), 1);
  }

  // The lasso's cropped cloud is previewed (the Cropped cloud tab): a lasso keeps part of the
  // dense cloud, a smaller one keeps fewer, a crossing one is not applied.
  void LassoPreviewsTheCroppedCloud() {
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    c->SetView(1.0, centre);
    editor_->findChild<QToolButton*>("tool-lasso")->click();
    auto loop = [&](double rx, double ry) {
      std::vector<Eigen::Vector2d> l;
      for (int i = 0; i < 36; ++i) l.push_back(centre + Eigen::Vector2d(rx * std::cos(i * M_PI / 18), ry * std::sin(i * M_PI / 18)));
      return l;
    };
    QCOMPARE(editor_->cropped_points(), -1);  // no lasso yet
    const int all = resectar::io::ReadPointCloud(case_ / "cloud" / "dense.ply").size();
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, loop(330, 260)));
    const int big = editor_->cropped_points();
    if (!qgetenv("RESECTAR_SCREENSHOT_DIR").isEmpty()) {  // for a person to look at
      editor_->findChild<QTabWidget*>("draw-3d")->setCurrentIndex(1);
      QTest::qWait(200);
      editor_->grab().save(qgetenv("RESECTAR_SCREENSHOT_DIR") + "/draw_crop_preview.png");
      editor_->findChild<QTabWidget*>("draw-3d")->setCurrentIndex(0);
    }
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, loop(120, 90)));
    const int small = editor_->cropped_points();
    std::printf("lasso preview: %d of %d points kept by the large lasso, %d by the small one\n", big, all, small);
    QVERIFY2(big > 0 && big < all, qPrintable(QString("%1 of %2").arg(big).arg(all)));
    QVERIFY2(small > 0 && small < big, qPrintable(QString("%1, %2").arg(small).arg(big)));
    QVERIFY(editor_->findChild<QTabWidget*>("draw-3d")->tabToolTip(1).contains(QString("%1 of %2").arg(small).arg(all)));
    Drag(c, ToWidget(c, w_, h_, 1.0, centre, {centre + Eigen::Vector2d(-200, -200), centre + Eigen::Vector2d(200, 200),
                                              centre + Eigen::Vector2d(200, -200), centre + Eigen::Vector2d(-200, 200)}));
    QCOMPARE(editor_->cropped_points(), -1);  // the crossing lasso is not applied
  }

  // Done-when of issue 15: on the sample, the simulated annotations are replaced with drawn ones
  // and the case registers. The demo's simulated rough strokes, pairs and lasso are redrawn on
  // the canvas with mouse events (strokes snapped by the canvas on release, not copied); each
  // pair's model point is given as PickModelPoint (what a click in the 3D view completes —
  // LassoAndPairsLandInCropAndInit tests the clicking). Register then runs with its defaults and
  // evaluate measures the tumours against the truth: the drawn annotations must do as well as
  // the simulated ones within 1 mm (median tumour error), and under 5 mm.
  void DrawnAnnotationsReplaceTheSimulatedAndRegister() {
    const fs::path demo = qgetenv("RESECTAR_DEMO_CASE").toStdString();
    const fs::path full = fs::path(tmp_.path().toStdString()) / "full";
    fs::remove_all(full);
    fs::create_directories(full);
    for (const auto& e : fs::directory_iterator(demo)) {
      const std::string n = e.path().filename().string();
      if (n == "annotations" || n == "registration" || n == "tracking" || n == "overlay" || n == "reports" || n == "logs") continue;
      fs::copy(e.path(), full / n, fs::copy_options::recursive);
    }
    fs::remove(full / "cloud" / "organ.ply");
    const auto ctx = resectar::io::CaseAnnotationContext(demo);
    const auto contours = resectar::io::ReadContours(demo / "annotations" / "contours.json", ctx);
    const auto init = resectar::io::ReadInit(demo / "annotations" / "init.json", ctx);
    const auto crop = resectar::io::ReadCrop(demo / "annotations" / "crop.json", ctx);
    editor_->Load(full);
    AnnotationCanvas* c = editor_->canvas();
    const Eigen::Vector2d centre((w_ - 1) / 2.0, (h_ - 1) / 2.0);
    int strokes = 0;
    editor_->findChild<QToolButton*>("tool-stroke")->click();
    for (const auto& k : contours.keyframes) {
      QVERIFY(editor_->ShowKeyframe(k.frame));
      c->SetView(1.0, centre);
      for (const auto& stroke : k.strokes) {
        Drag(c, ToWidget(c, w_, h_, 1.0, centre, stroke));
        ++strokes;
      }
    }
    QVERIFY(editor_->ShowKeyframe(init.frame));
    c->SetView(1.0, centre);
    editor_->findChild<QToolButton*>("tool-pair")->click();
    for (const auto& pair : init.pairs) {
      const QPointF at = ToWidget(c, w_, h_, 1.0, centre, {pair.pixel})[0];
      Send(c, QEvent::MouseButtonPress, at, Qt::LeftButton, Qt::LeftButton);
      Send(c, QEvent::MouseButtonRelease, at, Qt::LeftButton, Qt::NoButton);
      QVERIFY(c->doc().pending.has_value());
      editor_->PickModelPoint(pair.model_mm);
    }
    editor_->findChild<QToolButton*>("tool-lasso")->click();
    for (const auto& l : crop.lassos) {
      QVERIFY(editor_->ShowKeyframe(l.frame));
      c->SetView(1.0, centre);
      Drag(c, ToWidget(c, w_, h_, 1.0, centre, l.polygon));
    }
    QVERIFY(editor_->cropped_points() > 0);
    { const std::string why = editor_->Save(); QVERIFY2(why.empty(), why.c_str()); }
    QCOMPARE(static_cast<int>(resectar::io::ReadContours(full / "annotations" / "contours.json", ctx).keyframes.size()),
             static_cast<int>(contours.keyframes.size()));
    const resectar::pipeline::StageResult reg = resectar::pipeline::RunRegister(full, resectar::reg::CaseRegisterOptions{});
    QVERIFY2(reg.ok(), reg.message.c_str());
    const resectar::eval::EvaluateResult drawn = resectar::eval::RunEvaluate(full, resectar::eval::EvaluateOptions{});
    const auto simulated = nlohmann::json::parse(resectar::base::ReadFileBytes(demo / "reports" / "evaluate.json"));
    QVERIFY2(drawn.metrics.contains("tumour_tre_mm"), drawn.metrics.dump().c_str());
    const double d = drawn.metrics["tumour_tre_mm"]["median"].get<double>();
    const double s = simulated["metrics"]["tumour_tre_mm"]["median"].get<double>();
    std::printf("drawn annotations (%d strokes, %zu pairs, %zu lasso): register %s, tumour error median %.2f mm "
                "(the simulated annotations' %.2f mm)\n", strokes, init.pairs.size(), crop.lassos.size(), reg.message.c_str(), d, s);
    QVERIFY2(d < s + 1.0 && d < 5.0, qPrintable(QString("drawn %1 mm vs simulated %2 mm").arg(d).arg(s)));
  }

  // The Case step's wizard: the same checks as `new-case`; a bad calibration is refused in the
  // dialog, the fixed one creates the case and hands its folder on.
  void NewCaseWizardMakesACaseFromFiles() {
    const fs::path demo = qgetenv("RESECTAR_DEMO_CASE").toStdString();
    const resectar::io::CaseManifest m = resectar::io::LoadCase(demo);
    fs::path created;
    resectar::ui::NewCaseDialog dialog([&](const fs::path& d) { created = d; });
    dialog.show();
    QVERIFY(QTest::qWaitForWindowExposed(&dialog));
    const fs::path out = fs::path(tmp_.path().toStdString()) / "from files";
    std::string cal = resectar::base::ReadFileBytes(demo / m.calibration);
    const auto at = cal.find("image_width: 1280");
    QVERIFY(at != std::string::npos);
    cal.replace(at, 17, "image_width: 1920");
    const fs::path wrong = fs::path(tmp_.path().toStdString()) / "wrong.yml";
    resectar::base::WriteFileAtomic(wrong, cal);
    auto fill = [&](const char* name, const std::string& value) {
      auto* edit = dialog.findChild<QLineEdit*>(QString("option-") + name);
      QVERIFY2(edit, name);
      edit->setText(QString::fromStdString(value));
      emit edit->editingFinished();
    };
    fill("out", out.string());
    fill("organ", (demo / m.organ).string());
    fill("tumour", (demo / m.tumours[0].surface).string() + ";" + (demo / m.tumours[1].surface).string());
    fill("calibration", wrong.string());
    fill("exploration", (demo / m.exploration_video).string());
    fill("live", (demo / m.live_video).string());
    auto* create = dialog.findChild<QPushButton*>("create-case");
    create->click();
    QTRY_VERIFY_WITH_TIMEOUT(dialog.message().startsWith("Not created"), 30000);
    QVERIFY2(dialog.message().contains("wrong.yml is for 1920"), qPrintable(dialog.message()));
    QVERIFY(!fs::exists(out));
    fill("calibration", (demo / m.calibration).string());
    create->click();
    QTRY_VERIFY_WITH_TIMEOUT(!created.empty(), 60000);
    QCOMPARE(QString::fromStdString(created.string()), QString::fromStdString(out.string()));
    const resectar::io::CaseManifest made = resectar::io::LoadCase(out);
    QCOMPARE(static_cast<int>(made.tumours.size()), 2);
    QVERIFY(fs::exists(out / made.live_video));
  }
};

int main(int argc, char** argv) {
  resectar::ui::SetDefaultSurfaceFormat();
  QApplication app(argc, argv);
  AnnotateGuiTest test;
  return QTest::qExec(&test, argc, argv);
}

#include "annotate_gui_test.moc"
