// The workstation under Xvfb (CTest label `gui`, QtTest): step gating on a fresh case and what
// each step says is missing, Prepare run through the GUI's page giving the CLI's model package
// byte for byte, a cancelled run leaving the earlier model, margins saved to case.json, Run all
// stopping where an input is missing, and the window's screenshot checked by a known colour at a
// known pixel. On a copy of the README demo's case (gui_live): Register through the GUI against
// the CLI, the live convergence plot, Accept/Redo gating Live AR, cancels during Register and
// Reconstruct keeping the earlier results, the Live AR pixels, and one screenshot per step with
// colour checks (written to $RESECTAR_SCREENSHOT_DIR for docs/). Event-loop stalls while stages
// run and the Live AR fps against headless tracking are measured and printed, not asserted.
#include <filesystem>
#include <fstream>
#include <functional>

#include <QApplication>
#include <QImage>
#include <QCheckBox>
#include <QComboBox>
#include <QDoubleSpinBox>
#include <QLabel>
#include <QListWidget>
#include <QPlainTextEdit>
#include <QProgressBar>
#include <QPushButton>
#include <QSlider>
#include <QTabWidget>
#include <QThreadPool>
#include <QTimer>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <QTableWidget>
#include <QtTest/QtTest>

#include "core/base/file_util.h"
#include "core/base/sha256.h"
#include "core/io/calibration.h"
#include "core/phantom/calibration_captures.h"
#include "core/pipeline/readiness.h"
#include "core/recon/keyframes.h"
#include "core/reg/register_case.h"
#include "core/pipeline/stages.h"
#include "core/track/safety_layer.h"
#include "core/track/tracker.h"
#include "ui/calibration_dialog.h"
#include "ui/convergence_plot.h"
#include "ui/view3d.h"
#include "ui/gui.h"
#include "ui/main_window.h"
#include "ui/live_page.h"
#include "ui/replay_page.h"
#include "ui/stage_page.h"
#include "core/io/case_manifest.h"
#include "core/io/label_volume.h"
#include "core/io/ports.h"
#include "core/io/video.h"
#include "core/track/live.h"

namespace fs = std::filesystem;
using resectar::ui::MainWindow;
using resectar::ui::StagePage;

namespace {

// A pre-operative-only phantom (no videos): Prepare can run, Reconstruct cannot.
fs::path MakeCase(const QTemporaryDir& tmp, const char* name) {
  resectar::phantom::PhantomOptions o;
  o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
  o.preop_only = true;
  const fs::path c = fs::path(tmp.path().toStdString()) / name;
  const auto r = resectar::pipeline::RunPhantom(c, o);
  if (!r.ok()) qFatal("phantom: %s", r.message.c_str());
  return c;
}

std::map<std::string, std::string> ModelHashes(const fs::path& c) {
  std::map<std::string, std::string> h;
  for (const auto& e : fs::directory_iterator(c / "model")) {
    h[e.path().filename().string()] = resectar::base::Sha256File(e.path());
  }
  return h;
}

// Runs a page's stage and waits for it on the event loop (the GUI stays responsive meanwhile).
bool RunAndWait(StagePage* page, int timeout_ms = 120000) {
  if (!page->Run()) return false;
  QElapsedTimer t;
  t.start();
  while (page->running() && t.elapsed() < timeout_ms) QCoreApplication::processEvents(QEventLoop::AllEvents, 50);
  return !page->running();
}

// The README demo's case, or "" (the test skips) when the gui_live fixture did not set it.
fs::path DemoCase() {
  const QByteArray demo = qgetenv("RESECTAR_DEMO_CASE");
  return demo.isEmpty() ? fs::path() : fs::path(demo.toStdString());
}

// A copy of a case without its bulky outputs (overlay frames, tracking), so a test can change it.
// A live frame that a tracker with no prior (what the Live step does after a seek) tracks with
// confidence: frame 30 when it does, else the next of every 15th. The demo's COLMAP model differs
// between runs, and a cold start at frame 30 once failed where the headless run, coming from
// frame 15 with its prior, tracked it.
int ColdTrackedFrame(const fs::path& c) {
  const auto live = resectar::track::LoadLiveCase(c);
  resectar::track::Tracker tracker(resectar::track::BuildCaseDatabase(c, live, {}), live.camera);
  auto video = resectar::io::VideoReader::OpenFile(c / resectar::io::LoadCase(c).live_video);
  for (int f = 30; f < 300; f += 15) {
    video.Seek(f);
    cv::Mat frame;
    if (!video.Read(&frame)) break;
    tracker.Reset();
    if (tracker.Track(frame).status == resectar::track::TrackStatus::kTracking) return f;
  }
  return 30;
}

fs::path CopyCase(const fs::path& from, const fs::path& to) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from)) {
    const std::string name = e.path().filename().string();
    if (name == "overlay" || name == "tracking" || name == "logs") continue;
    fs::copy(e.path(), to / name, fs::copy_options::recursive);
  }
  return to;
}

std::string Hash(const fs::path& f) { return resectar::base::Sha256File(f); }

// The longest gap between the event loop's turns while `busy` holds (a 5 ms timer): what a user
// feels as a stall.
class StallMeter {
 public:
  StallMeter() {
    timer_.setInterval(5);
    QObject::connect(&timer_, &QTimer::timeout, [this] {
      const qint64 now = clock_.nsecsElapsed();
      if (last_ > 0) max_ms_ = std::max(max_ms_, (now - last_) / 1e6);
      last_ = now;
    });
    clock_.start();
    timer_.start();
  }
  double max_ms() const { return max_ms_; }

 private:
  QTimer timer_;
  QElapsedTimer clock_;
  qint64 last_ = 0;
  double max_ms_ = 0.0;
};

// The first pixel of `colour` in the rectangle, or (-1, -1).
QPoint FindColour(const QImage& img, const QRect& r, const QColor& colour, int tolerance = 0) {
  for (int y = std::max(0, r.top()); y <= std::min(img.height() - 1, r.bottom()); ++y)
    for (int x = std::max(0, r.left()); x <= std::min(img.width() - 1, r.right()); ++x) {
      const QColor c = img.pixelColor(x, y);
      if (std::abs(c.red() - colour.red()) <= tolerance && std::abs(c.green() - colour.green()) <= tolerance &&
          std::abs(c.blue() - colour.blue()) <= tolerance)
        return {x, y};
    }
  return {-1, -1};
}

// Sentinel pixels (every `step`-th row and column) where a displayed image differs from the BGR
// image it should show, or from another displayed image.
int Differing(const QImage& shown, const cv::Mat& bgr, int step) {
  int n = 0;
  for (int y = 0; y < bgr.rows; y += step)
    for (int x = 0; x < bgr.cols; x += step) {
      const cv::Vec3b e = bgr.at<cv::Vec3b>(y, x);
      const QColor q = shown.pixelColor(x, y);
      n += q.red() != e[2] || q.green() != e[1] || q.blue() != e[0];
    }
  return n;
}
int Differing(const QImage& a, const QImage& b, int step) {
  int n = 0;
  for (int y = 0; y < a.height(); y += step)
    for (int x = 0; x < a.width(); x += step) n += a.pixelColor(x, y) != b.pixelColor(x, y);
  return n;
}

// Runs the application's own event loop (as exec() does: a processEvents spin would take a core,
// qWait sleeps between turns) until `done` or the timeout.
void RunEventLoopUntil(const std::function<bool()>& done, qint64 timeout_ms) {
  QElapsedTimer t;
  t.start();
  QEventLoop loop;
  QTimer poll;
  QObject::connect(&poll, &QTimer::timeout, [&] {
    if (done() || t.elapsed() > timeout_ms) loop.quit();
  });
  poll.start(50);
  loop.exec();
}

// A widget's rectangle in the window's coordinates.
QRect InWindow(const QWidget* w) { return QRect(w->mapTo(w->window(), QPoint(0, 0)), w->size()); }

}  // namespace

class GuiTest : public QObject {
  Q_OBJECT
 private slots:
  void StepGatingNamesWhatIsMissing() {
    QTemporaryDir tmp;
    const fs::path c = MakeCase(tmp, "case");
    MainWindow w;
    QVERIFY(w.StepEnabled("case"));
    QVERIFY(!w.StepEnabled("prepare"));
    QCOMPARE(QString::fromStdString(w.StepMissing("prepare")), QString("open a case first"));
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.StepEnabled("prepare"));
    QVERIFY(!w.StepEnabled("reconstruct"));
    QVERIFY(w.StepMissing("reconstruct").find("no exploration video") != std::string::npos);
    QVERIFY(!w.StepEnabled("register"));
    QCOMPARE(QString::fromStdString(w.StepMissing("register")), QString("no model: run Prepare"));
    QVERIFY(!w.StepEnabled("live"));
    QVERIFY(w.StepEnabled("replay"));  // it says when the case has no session yet
    QVERIFY(!w.StepEnabled("roi-track"));  // a mono case
    QVERIFY(w.StepMissing("roi-track").find("stereo") != std::string::npos);
    QVERIFY(!w.StepEnabled("safety-volume"));  // a mono case
    QVERIFY(w.StepMissing("safety-volume").find("stereo") != std::string::npos);
    QVERIFY(!w.ShowStep("register"));
    QVERIFY(w.ShowStep("prepare"));
    QVERIFY(!w.OpenCase(c / "preop"));  // not a case: refused, the open case stays
    QCOMPARE(w.case_dir(), fs::absolute(c).lexically_normal());
  }

  void PrepareThroughTheGuiGivesTheCliModel() {
    QTemporaryDir tmp;
    const fs::path gui_case = MakeCase(tmp, "gui");
    const fs::path cli_case = MakeCase(tmp, "cli");
    QVERIFY(resectar::pipeline::RunPrepare(cli_case, {}).ok());
    MainWindow w;
    QVERIFY(w.OpenCase(gui_case));
    StagePage* page = w.Page("prepare");
    QVERIFY(page);
    QVERIFY(RunAndWait(page));
    QVERIFY(page->last_result() && page->last_result()->ok());
    const auto gui = ModelHashes(gui_case), cli = ModelHashes(cli_case);
    QCOMPARE(gui.size(), cli.size());
    for (const auto& [name, hash] : cli) QCOMPARE(QString::fromStdString(gui.at(name)), QString::fromStdString(hash));
    // The step bar follows: Register now waits for the reconstruction, not the model.
    QVERIFY(w.StepMissing("register").find("no reconstruction") != std::string::npos);
  }

  void ACancelledRunLeavesTheEarlierModel() {
    QTemporaryDir tmp;
    const fs::path c = MakeCase(tmp, "case");
    QVERIFY(resectar::pipeline::RunPrepare(c, {}).ok());
    const auto before = ModelHashes(c);
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    StagePage* page = w.Page("prepare");
    QVERIFY(page->Run());
    page->Cancel();
    QElapsedTimer t;
    t.start();
    while (page->running() && t.elapsed() < 60000) QCoreApplication::processEvents(QEventLoop::AllEvents, 50);
    QVERIFY(page->last_result());
    QCOMPARE(page->last_result()->status, resectar::pipeline::StageStatus::kCancelled);
    QVERIFY(ModelHashes(c) == before);
  }

  // The Live AR view on a registered case (the README demo's output, a CTest fixture): the
  // displayed frame is exactly what the OverlayRenderer composes for the tracked pose.
  void LiveShowsTheOverlayRenderersPixels() {
    const QByteArray demo = qgetenv("RESECTAR_DEMO_CASE");
    if (demo.isEmpty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo.toStdString(), fs::path(tmp.path().toStdString()) / "case");
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(!w.ShowStep("live"));  // not accepted yet
    w.findChild<QPushButton*>("accept")->click();
    QVERIFY(w.ShowStep("live"));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    const int f = ColdTrackedFrame(c);
    const auto shown = w.Live()->ShowFrame(f);
    QCOMPARE(shown.tracked.status, resectar::track::TrackStatus::kTracking);
    // An independent tracker and renderer on the same frame.
    const auto live = resectar::track::LoadLiveCase(c);
    resectar::track::Tracker tracker(resectar::track::BuildCaseDatabase(c, live, {}), live.camera);
    resectar::guide::OverlayRenderer renderer(live.scene, live.camera);
    auto video = resectar::io::VideoReader::OpenFile(c / resectar::io::LoadCase(c).live_video);
    video.Seek(f);
    cv::Mat frame;
    QVERIFY(video.Read(&frame));
    const auto tracked = tracker.Track(frame);
    cv::Mat expected = frame.clone();
    renderer.Draw(&expected, tracked.camera_from_reference, {true, resectar::track::StatusText(tracked)});
    const QImage img = w.Live()->view()->frame();
    QCOMPARE(img.width(), expected.cols);
    QCOMPARE(img.height(), expected.rows);
    QCOMPARE(Differing(img, expected, 3), 0);
    // On screen, scaled to fit: the centre of the drawn image shows the frame's centre.
    const QRect r = w.Live()->view()->ImageRect();
    QVERIFY(r.width() > 0);
    // Mean colours of the same small region (a single pixel may fall on a thin wireframe line in
    // one and between lines in the other after the smooth scaling: a fluke seen once in CI).
    const QImage screen = w.Live()->view()->grab().toImage();
    auto mean = [](const QImage& im, const QPoint& c, int half) {
      double red = 0, green = 0;
      int n = 0;
      for (int y = c.y() - half; y <= c.y() + half; ++y)
        for (int x = c.x() - half; x <= c.x() + half; ++x) {
          const QColor q = im.pixelColor(x, y);
          red += q.red();
          green += q.green();
          ++n;
        }
      return std::make_pair(red / n, green / n);
    };
    const int half = 8;
    const auto on_screen = mean(screen, r.center(), half);
    const auto source = mean(img, QPoint(img.width() / 2, img.height() / 2),
                             static_cast<int>(std::lround(half * static_cast<double>(img.width()) / r.width())));
    QVERIFY2(std::abs(on_screen.first - source.first) < 40 && std::abs(on_screen.second - source.second) < 40,
             qPrintable(QString("screen %1,%2 source %3,%4").arg(on_screen.first).arg(on_screen.second).arg(source.first).arg(source.second)));
    // The display cost of a frame on the GUI thread (measured, not asserted): painting the
    // QImage scaled (the worker thread makes the QImage; its copy is timed apart).
    const QImage ready = resectar::ui::ToQImage(expected);
    QElapsedTimer t;
    t.start();
    for (int i = 0; i < 30; ++i) {
      w.Live()->view()->SetFrame(ready);
      w.Live()->view()->repaint();
    }
    const double paint_ms = t.nsecsElapsed() / 1e6 / 30;
    t.restart();
    for (int i = 0; i < 30; ++i) {
      const QImage copy = resectar::ui::ToQImage(expected);
      Q_UNUSED(copy);
    }
    qInfo("display cost: %.2f ms per 1280x720 frame painted scaled to %dx%d on the GUI thread; the QImage conversion "
          "on the worker %.2f ms", paint_ms, r.width(), r.height(), t.nsecsElapsed() / 1e6 / 30);

    // A layer toggle: without the organ's wireframe the view shows what a renderer without it draws.
    auto* wire = w.Live()->findChild<QCheckBox*>("option-organ-wireframe");
    QVERIFY(wire && wire->isChecked());
    wire->setChecked(false);
    const auto again = w.Live()->ShowFrame(f);
    resectar::guide::OverlayOptions no_wire;
    no_wire.organ_wireframe = false;
    resectar::guide::OverlayRenderer plain(live.scene, live.camera, no_wire);
    cv::Mat expected_plain = frame.clone();
    plain.Draw(&expected_plain, again.tracked.camera_from_reference, {true, resectar::track::StatusText(again.tracked)});
    const QImage img2 = w.Live()->view()->frame();
    QCOMPARE(Differing(img2, expected_plain, 3), 0);
    QVERIFY(Differing(img2, img, 3) > 100);  // the wireframe is gone

    // The port choice offers the case's ports; one port's rings are what a renderer for that port draws.
    auto* port = w.Live()->findChild<QComboBox*>("option-port");
    QVERIFY(port);
    QCOMPARE(port->count(), 1 + static_cast<int>(resectar::io::ReadPorts(c / "ports.json").ports.size()));
    port->setCurrentIndex(port->findData(QString("left")));
    QVERIFY(port->currentIndex() > 0);
    const auto third = w.Live()->ShowFrame(f);
    resectar::guide::OverlayOptions left = no_wire;
    left.port = "left";
    resectar::guide::OverlayRenderer left_renderer(live.scene, live.camera, left);
    cv::Mat expected_left = frame.clone();
    left_renderer.Draw(&expected_left, third.tracked.camera_from_reference, {true, resectar::track::StatusText(third.tracked)});
    const QImage img3 = w.Live()->view()->frame();
    QCOMPARE(Differing(img3, expected_left, 3), 0);
    QVERIFY(Differing(img3, img2, 3) > 50);  // the right port's rings are gone
  }

  // The stereo layers on the Live AR view (issue 19): with a safety-volume result and a raised
  // deformation alarm in the case (written here for one frame), the view shows the renderer's
  // frame with GuidanceLayers' drawing on top — the safety layer on by default when the case has
  // one, off at its check box.
  void LiveShowsTheStereoLayers() {
    const QByteArray demo = qgetenv("RESECTAR_DEMO_CASE");
    if (demo.isEmpty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo.toStdString(), fs::path(tmp.path().toStdString()) / "case");
    const int f = ColdTrackedFrame(c);
    {
      fs::create_directories(c / "safety");
      std::string header = "frame,time_s,status,corners,inliers,volume_frame,carry_inliers,centre_x,centre_y,centre_z,"
                           "radius_a,radius_b,radius_c,q_w,q_x,q_y,q_z,r00,r01,r02,r10,r11,r12,r20,r21,r22,t_x,t_y,t_z,"
                           "nearest_tool,nearest_volume_mm,nearest_surface_mm,gauge,tool1_volume_mm,tool1_surface_mm,polygon\n";
      const std::string row = std::to_string(f) + ",0,tracked,40,40," + std::to_string(f) +
                              ",40,0,0,80,12,12,4,1,0,0,0,1,0,0,0,1,0,0,0,1,0,0,0,1,0.5,1.0,danger,0.5,1.0,"
                              "600:320;680:320;680:400;600:400\n";
      resectar::base::WriteFileAtomic(c / "safety" / "track.csv", header + row);
      resectar::base::WriteFileAtomic(c / "safety" / "safety.json",
                                      R"({"shape": "ellipsoid", "offset_mm": 2.0, "gauge_mm": [2.0, 20.0]})");
      fs::create_directories(c / "roi");
      resectar::base::WriteFileAtomic(
          c / "roi" / "track.csv",
          "frame,time_s,status_left,status_right,poi_x_mm,poi_y_mm,poi_z_mm,poi_left_u,poi_left_v,poi_right_u,poi_right_v,"
          "residual_left,residual_right,iterations_left,iterations_right,non_affine,alarm,patch_strain\n" +
              std::to_string(f) + ",0,tracked,tracked,1,2,60,100,100,90,100,0.1,0.1,3,3,0.03,1,0.01\n");
    }
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    w.findChild<QPushButton*>("accept")->click();
    QVERIFY(w.ShowStep("live"));
    auto* safety = w.Live()->findChild<QCheckBox*>("option-safety");
    QVERIFY(safety && safety->isChecked());
    auto* alarm = w.Live()->findChild<QCheckBox*>("option-alarm");
    QVERIFY(alarm && alarm->isChecked());
    const auto shown = w.Live()->ShowFrame(f);
    QCOMPARE(shown.tracked.status, resectar::track::TrackStatus::kTracking);
    const auto live = resectar::track::LoadLiveCase(c);
    resectar::guide::OverlayRenderer renderer(live.scene, live.camera);
    auto video = resectar::io::VideoReader::OpenFile(c / resectar::io::LoadCase(c).live_video);
    video.Seek(f);
    cv::Mat frame;
    QVERIFY(video.Read(&frame));
    cv::Mat plain = frame.clone();
    renderer.Draw(&plain, shown.tracked.camera_from_reference, {true, resectar::track::StatusText(shown.tracked)});
    cv::Mat expected = plain.clone();
    const resectar::track::GuidanceLayers layers(c, true, true);
    layers.Draw(f, &expected);
    QCOMPARE(Differing(w.Live()->view()->frame(), expected, 3), 0);
    QVERIFY(Differing(w.Live()->view()->frame(), plain, 3) > 1000);  // the banner, the tinted volume, the gauge
    // The volume's centre (0, 0, 80) mm is tinted red: a tool 1 mm away is in the danger band.
    const QColor centre = w.Live()->view()->frame().pixelColor(static_cast<int>(live.camera.cx()), static_cast<int>(live.camera.cy()));
    QVERIFY2(centre.red() > centre.green() + 20, qPrintable(QString("centre %1,%2").arg(centre.red()).arg(centre.green())));
    // Both layers off: the renderer's frame alone.
    safety->setChecked(false);
    alarm->setChecked(false);
    w.Live()->ShowFrame(f);
    QCOMPARE(Differing(w.Live()->view()->frame(), plain, 3), 0);
  }

  // A frame without a confident pose (the lens-cleaning blackout) shows no model: the centre of
  // the frame is the recorded one, and the status says NO OVERLAY.
  void NoOverlayWhenUnsure() {
    const QByteArray demo = qgetenv("RESECTAR_DEMO_CASE");
    if (demo.isEmpty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    const fs::path c = demo.toStdString();
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    const auto shown = w.Live()->ShowFrame(222);  // 14.8 s: inside the blackout (14.4–15.4 s)
    QVERIFY(shown.tracked.status != resectar::track::TrackStatus::kTracking);
    QVERIFY(w.Live()->status()->text().startsWith("NO OVERLAY"));
    auto video = resectar::io::VideoReader::OpenFile(c / resectar::io::LoadCase(c).live_video);
    video.Seek(222);
    cv::Mat frame;
    QVERIFY(video.Read(&frame));
    const QImage img = w.Live()->view()->frame();
    for (int y = frame.rows / 4; y < 3 * frame.rows / 4; y += 7)
      for (int x = frame.cols / 4; x < 3 * frame.cols / 4; x += 7) {
        const cv::Vec3b e = frame.at<cv::Vec3b>(y, x);
        const QColor q = img.pixelColor(x, y);
        QVERIFY(q.red() == e[2] && q.green() == e[1] && q.blue() == e[0]);
      }
  }

  void MarginsAreSavedToTheCase() {
    QTemporaryDir tmp;
    const fs::path c = MakeCase(tmp, "case");
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    const auto manifest = resectar::io::LoadCase(c);
    QVERIFY(!manifest.tumours.empty());
    auto* spin = w.findChild<QDoubleSpinBox*>(QString::fromStdString("margin-" + manifest.tumours[0].name));
    QVERIFY(spin);
    QCOMPARE(spin->value(), manifest.tumours[0].margin_mm);
    QVERIFY(RunAndWait(w.Page("prepare")));
    auto prepare_state = [&w] {
      QThreadPool::globalInstance()->waitForDone(30000);  // the Case step's states are read off the GUI thread
      QCoreApplication::processEvents();
      for (const auto& st : w.stage_states())
        if (st.stage == "prepare") return st;
      return resectar::pipeline::StageState();
    };
    QVERIFY(prepare_state().has_report && prepare_state().changed_inputs.empty());
    spin = w.findChild<QDoubleSpinBox*>(QString::fromStdString("margin-" + manifest.tumours[0].name));  // rebuilt after the run
    QVERIFY(spin);
    spin->setValue(7.5);
    auto* save = w.findChild<QPushButton*>("save-margins");
    QVERIFY(save && save->isEnabled());
    save->click();
    const auto saved = resectar::io::LoadCase(c);
    QCOMPARE(saved.tumours[0].margin_mm, 7.5);
    for (std::size_t i = 1; i < saved.tumours.size(); ++i) QCOMPARE(saved.tumours[i].margin_mm, manifest.tumours[i].margin_mm);
    // The model is stale now (case.json is one of its inputs), and the Case step says so.
    QCOMPARE(prepare_state().changed_inputs, std::vector<std::string>{"case.json"});
    // Prepare then builds that margin.
    QVERIFY(RunAndWait(w.Page("prepare")));
    const auto model = nlohmann::json::parse(resectar::base::ReadFileBytes(c / "model" / "model.json"));
    QCOMPARE(model["tumours"][0]["margin_mm"].get<double>(), 7.5);
  }

  // A label-volume case: its slices with the labels named; then the 3D view's Slicer habits
  // (a double-click maximises it, again restores) and Esc cancelling a run.
  void LabelSlicesMaximiseAndEsc() {
    QTemporaryDir tmp;
    resectar::phantom::PhantomOptions o;
    o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
    o.preop_only = true;
    o.label_volume = true;
    const fs::path c = fs::path(tmp.path().toStdString()) / "labels";
    QVERIFY(resectar::pipeline::RunPhantom(c, o).ok());
    const auto volume = resectar::io::ReadLabelVolume(c / resectar::io::LoadCase(c).label_volume);
    int tumour_k = -1;  // a slice through T1 (label 2)
    for (int k = 0; k < volume.size[2] && tumour_k < 0; ++k)
      for (int j = 0; j < volume.size[1] && tumour_k < 0; ++j)
        for (int i = 0; i < volume.size[0]; ++i)
          if (volume.at(i, j, k) == 2) {
            tumour_k = k;
            break;
          }
    QVERIFY(tumour_k >= 0);
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.ShowStep("prepare"));
    QVERIFY(w.ShowView("prepare", "Label slices"));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    auto* slider = w.findChild<QSlider*>("slice");
    QVERIFY(slider && slider->isEnabled());
    QCOMPARE(slider->maximum(), volume.size[2] - 1);
    slider->setValue(tumour_k);
    const QString text = w.findChild<QLabel*>("slice-label")->text();
    QVERIFY2(text.contains("kidney") && text.contains("T1"), qPrintable(text));
    const QImage shot = w.grab().toImage();
    const QRect views = InWindow(w.Page("prepare")->views());
    QVERIFY(FindColour(shot, views, QColor(205, 120, 100)).x() >= 0);  // the organ's outline
    QVERIFY(FindColour(shot, views, QColor(200, 40, 220)).x() >= 0);   // the tumour's

    // The model view: a left-drag rotates, `r` resets; a double-click maximises it (the controls
    // and the step bar go), again restores.
    StagePage* page = w.Page("prepare");
    QVERIFY(RunAndWait(page));
    QVERIFY(w.ShowView("prepare", "Model"));
    QTest::qWait(100);
    auto* view = w.findChild<resectar::ui::View3D*>("model-view");
    QVERIFY(view);
    auto* vtk = view->findChild<QWidget*>();
    QVERIFY(vtk);
    const Eigen::Vector3d home = view->CameraPosition();
    {
      const QPoint from = vtk->rect().center(), to = from + QPoint(150, 40);
      QMouseEvent press(QEvent::MouseButtonPress, from, Qt::LeftButton, Qt::LeftButton, Qt::NoModifier);
      QCoreApplication::sendEvent(vtk, &press);
      for (int i = 1; i <= 10; ++i) {
        QMouseEvent move(QEvent::MouseMove, from + (to - from) * i / 10, Qt::NoButton, Qt::LeftButton, Qt::NoModifier);
        QCoreApplication::sendEvent(vtk, &move);
      }
      QMouseEvent release(QEvent::MouseButtonRelease, to, Qt::LeftButton, Qt::NoButton, Qt::NoModifier);
      QCoreApplication::sendEvent(vtk, &release);
    }
    const Eigen::Vector3d rotated = view->CameraPosition();
    QVERIFY2((rotated - home).norm() > 1e-3 * home.norm(), "a left-drag did not move the camera");
    QTest::keyClick(vtk, 'r');
    QVERIFY2((view->CameraPosition() - home).norm() < 1e-6 * home.norm(), "r did not reset the view");
    QTest::mouseDClick(vtk, Qt::LeftButton, Qt::NoModifier, vtk->rect().center());
    QVERIFY(page->maximised());
    QVERIFY(w.findChild<QListWidget*>("steps")->isHidden());
    QTest::mouseDClick(vtk, Qt::LeftButton, Qt::NoModifier, vtk->rect().center());
    QVERIFY(!page->maximised());
    QVERIFY(!w.findChild<QListWidget*>("steps")->isHidden());

    // Esc cancels a run; the model stays.
    const auto before = ModelHashes(c);
    QVERIFY(page->Run());
    QTest::keyClick(page, Qt::Key_Escape);
    QElapsedTimer t;
    t.start();
    while (page->running() && t.elapsed() < 60000) QCoreApplication::processEvents(QEventLoop::AllEvents, 50);
    QCOMPARE(page->last_result()->status, resectar::pipeline::StageStatus::kCancelled);
    QVERIFY(ModelHashes(c) == before);
  }

  void RunAllStopsWhereAnInputIsMissing() {
    QTemporaryDir tmp;
    const fs::path c = MakeCase(tmp, "case");  // no videos: prepare runs, reconstruct cannot
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.RunAll());
    QElapsedTimer t;
    t.start();
    while (w.running_all() && t.elapsed() < 120000) QCoreApplication::processEvents(QEventLoop::AllEvents, 50);
    QVERIFY(!w.running_all());
    QVERIFY(fs::exists(c / "model" / "model.json"));
    const QString status = w.run_all_status()->text();
    QVERIFY2(status.startsWith("Stopped before reconstruct") && status.contains("no exploration video"), qPrintable(status));
    auto* bar = w.findChild<QProgressBar*>("run-all-prepare");
    QVERIFY(bar);
    QCOMPARE(bar->value(), 1000);
    QCOMPARE(w.findChild<QProgressBar*>("run-all-reconstruct")->value(), 0);
  }

  // The Case step's Calibration…: the case's laparoscope calibrated from pattern views through
  // the calibrate stage's own form; the calibration it replaces is kept as camera.previous.yml.
  void CalibrationFromTheCaseStep() {
    QTemporaryDir tmp;
    const fs::path c = MakeCase(tmp, "case");
    const fs::path captures = fs::path(tmp.path().toStdString()) / "captures";
    resectar::phantom::CaptureOptions co;
    co.views = 8;
    const auto truth = resectar::io::ReadCalibration(c / "calibration" / "camera.yml");
    resectar::phantom::WriteCalibrationCaptures(captures, truth, co);
    const std::string before = resectar::base::ReadFileBytes(c / "calibration" / "camera.yml");
    MainWindow w;
    QVERIFY(!w.findChild<QPushButton*>("calibration")->isEnabled());
    QVERIFY(w.OpenCase(c));
    QTRY_VERIFY(w.findChild<QPushButton*>("calibration")->isEnabled());
    auto* dialog = w.OpenCalibration();
    QVERIFY(dialog);
    StagePage* page = dialog->page();
    page->options().SetWord("images", (captures / "chessboard" / "left").string());
    page->options().SetWord("pattern", "chessboard:9x6:10");
    QVERIFY(RunAndWait(page));
    QVERIFY2(page->last_result() && page->last_result()->ok(), page->last_result() ? page->last_result()->message.c_str() : "no result");
    const auto got = resectar::io::ReadCalibration(c / "calibration" / "camera.yml");
    QVERIFY2(std::abs(got.left.fx() - truth.left.fx()) < 0.003 * truth.left.fx(), qPrintable(QString::number(got.left.fx())));
    QCOMPARE(resectar::base::ReadFileBytes(c / "calibration" / "camera.previous.yml"), before);
    // A run that fails (no pattern in the folder) keeps the calibration it has.
    const std::string after = resectar::base::ReadFileBytes(c / "calibration" / "camera.yml");
    page->options().SetWord("images", tmp.path().toStdString());
    QVERIFY(RunAndWait(page));
    QVERIFY(page->last_result() && !page->last_result()->ok());
    QCOMPARE(resectar::base::ReadFileBytes(c / "calibration" / "camera.yml"), after);
    dialog->close();
  }

  // Register through the GUI on one copy of the demo case and through the stage function the CLI
  // calls on another: the same registration. The convergence plot fills while the solver runs;
  // Accept opens Live AR; a Redo with other options needs a new Accept; a cancelled Redo keeps
  // the accepted registration.
  void RegisterThroughTheGuiGivesTheCliRegistration() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path gui_case = CopyCase(demo, fs::path(tmp.path().toStdString()) / "gui");
    const fs::path cli_case = CopyCase(demo, fs::path(tmp.path().toStdString()) / "cli");
    QVERIFY(resectar::pipeline::RunRegister(cli_case, {}).ok());
    MainWindow w;
    QVERIFY(w.OpenCase(gui_case));
    QVERIFY(w.ShowStep("register"));
    w.show();
    StagePage* page = w.Page("register");
    auto* plot = w.findChild<resectar::ui::ConvergencePlot*>("convergence");
    QVERIFY(plot);
    StallMeter stalls;
    QVERIFY(page->Run());
    int live_points = 0;
    QElapsedTimer t;
    t.start();
    while (page->running() && t.elapsed() < 180000) {
      QCoreApplication::processEvents(QEventLoop::AllEvents, 20);
      if (page->running()) live_points = std::max(live_points, plot->points());
    }
    QVERIFY(page->last_result() && page->last_result()->ok());
    QVERIFY2(live_points > 5, "the plot had no iterations while the solver ran");
    qInfo("event-loop stall while register ran: max %.1f ms", stalls.max_ms());
    // The same registration as the CLI: the same solver on the same inputs, the same start.
    // Not asserted bit for bit: the result jitters under round-off (a 1e-12 relative change of
    // --lambda-landmark moved s by 4.7e-5 and the translation by 0.17 mm on this case, because
    // the correspondences are re-matched discretely every iteration), and a CI machine once
    // gave the GUI's run a different last bit somewhere (register now runs in the default
    // floating-point mode whatever the GUI thread's is). The bounds are 20× that jitter and far
    // below what a different option or input gives (--no-multi-start: another start).
    using nlohmann::json;
    const json g = json::parse(resectar::base::ReadFileBytes(gui_case / "registration" / "result.json"));
    const json l = json::parse(resectar::base::ReadFileBytes(cli_case / "registration" / "result.json"));
    const double gs = g["scale_mm_per_sfm_unit"].get<double>(), ls = l["scale_mm_per_sfm_unit"].get<double>();
    double pose = 0.0;
    for (int r = 0; r < 3; ++r)
      for (int col = 0; col < 4; ++col)
        pose = std::max(pose, std::abs(g["reference_from_model"][r][col].get<double>() - l["reference_from_model"][r][col].get<double>()));
    const double gm = g["result"]["residuals"]["point_median_mm"].get<double>(), lm = l["result"]["residuals"]["point_median_mm"].get<double>();
    const std::string same = "GUI s " + std::to_string(gs) + " vs CLI " + std::to_string(ls) + ", largest pose entry difference " +
                             std::to_string(pose) + ", median " + std::to_string(gm) + " vs " + std::to_string(lm) + " mm, start " +
                             g["start"]["chosen"].get<std::string>() + " vs " + l["start"]["chosen"].get<std::string>();
    qInfo("%s", same.c_str());
    QVERIFY2(g["start"]["chosen"] == l["start"]["chosen"], same.c_str());
    QVERIFY2(std::abs(gs - ls) < 1e-3 * ls, same.c_str());
    QVERIFY2(pose < 3.0, same.c_str());  // translation entries [mm]; rotation entries move far less
    QVERIFY2(std::abs(gm - lm) < 0.05, same.c_str());
    // The plot after the run is iterations.csv.
    std::ifstream csv(gui_case / "registration" / "iterations.csv");
    int rows = -1;
    for (std::string line; std::getline(csv, line);) ++rows;
    QCOMPARE(plot->points(), rows);

    // Accept opens Live AR.
    QVERIFY(!w.StepEnabled("live"));
    QVERIFY(w.StepMissing("live").find("not accepted") != std::string::npos);
    auto* accept = w.findChild<QPushButton*>("accept");
    QVERIFY(accept && accept->isEnabled());
    accept->click();
    QVERIFY(w.StepEnabled("live"));
    QVERIFY(!accept->isEnabled());
    const std::string accepted_hash = Hash(gui_case / "registration" / "result.json");

    // A cancelled Redo (mid-solve) keeps the accepted registration.
    page->options().SetWord("levels", "3");
    QVERIFY(page->Run());
    t.restart();
    while (page->running() && plot->points() < 3 && t.elapsed() < 60000) QCoreApplication::processEvents(QEventLoop::AllEvents, 10);
    page->Cancel();
    while (page->running() && t.elapsed() < 120000) QCoreApplication::processEvents(QEventLoop::AllEvents, 20);
    QCOMPARE(page->last_result()->status, resectar::pipeline::StageStatus::kCancelled);
    QCOMPARE(Hash(gui_case / "registration" / "result.json"), accepted_hash);
    QVERIFY(w.StepEnabled("live"));

    // A finished Redo with other options replaces the registration: Live AR waits for a new Accept.
    QVERIFY(RunAndWait(page, 180000));
    QVERIFY(page->last_result()->ok());
    const json redo = json::parse(resectar::base::ReadFileBytes(gui_case / "registration" / "result.json"));
    QCOMPARE(redo["levels"].get<int>(), 3);
    QVERIFY(!w.StepEnabled("live"));
    QVERIFY(accept->isEnabled());
  }

  void CancelDuringReconstructKeepsTheReconstruction() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo, fs::path(tmp.path().toStdString()) / "case");
    const std::string keyframes = Hash(c / "keyframes" / "keyframes.json"), cloud = Hash(c / "cloud" / "dense.ply");
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.ShowStep("reconstruct"));
    w.show();
    StagePage* page = w.Page("reconstruct");
    StallMeter stalls;
    QVERIFY(page->Run());
    // Into COLMAP's work (its log lines reach the Log tab), then cancel.
    QElapsedTimer t;
    t.start();
    while (page->running() && !page->log()->toPlainText().contains("colmap") && t.elapsed() < 120000)
      QCoreApplication::processEvents(QEventLoop::AllEvents, 20);
    QVERIFY2(page->log()->toPlainText().contains("colmap"), "COLMAP's log did not reach the Log tab");
    page->Cancel();
    while (page->running() && t.elapsed() < 180000) QCoreApplication::processEvents(QEventLoop::AllEvents, 20);
    QCOMPARE(page->last_result()->status, resectar::pipeline::StageStatus::kCancelled);
    QCOMPARE(Hash(c / "keyframes" / "keyframes.json"), keyframes);
    QCOMPARE(Hash(c / "cloud" / "dense.ply"), cloud);
    qInfo("event-loop stall while reconstruct ran (until cancelled after %.1f s): max %.1f ms", t.elapsed() / 1e3,
          stalls.max_ms());
  }

  // Run all on a copy of the demo case: every stage again (its annotations kept), each bar full,
  // and the event loop's longest stall over the whole run (printed).
  void RunAllOnTheDemoCase() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo, fs::path(tmp.path().toStdString()) / "case");
    const std::string init = Hash(c / "annotations" / "init.json");
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    w.show();
    StallMeter stalls;
    QElapsedTimer t;
    t.start();
    QVERIFY(w.RunAll());
    RunEventLoopUntil([&] { return !w.running_all(); }, 600000);
    QVERIFY(!w.running_all());
    QVERIFY2(w.run_all_status()->text().startsWith("All stages done"), qPrintable(w.run_all_status()->text()));
    for (const std::string& stage : MainWindow::RunAllStages())
      QCOMPARE(w.findChild<QProgressBar*>(QString::fromStdString("run-all-" + stage))->value(), 1000);
    QCOMPARE(Hash(c / "annotations" / "init.json"), init);  // the operator's annotations are kept
    QVERIFY(w.StepEnabled("register") && !w.StepEnabled("live"));  // a new registration, not accepted yet
    qInfo("Run all (prepare, reconstruct, register) took %.1f s; event-loop stall max %.1f ms", t.elapsed() / 1e3,
          stalls.max_ms());
  }

  // The check images' layers: all off is the keyframe itself; the registered organ alone tints
  // and outlines it; drawn off the GUI thread.
  void CheckImageLayersToggle() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    MainWindow w;
    QVERIFY(w.OpenCase(demo));
    QVERIFY(w.ShowStep("register"));
    QVERIFY(w.ShowView("register", "Check images"));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    auto settle = [] {
      QThreadPool::globalInstance()->waitForDone(30000);
      QTest::qWait(30);
    };
    settle();
    for (const char* layer : {"layer-registered-organ", "layer-rigid-baseline", "layer-tumours", "layer-strokes",
                              "layer-fragments", "layer-support", "layer-legend"}) {
      auto* box = w.findChild<QCheckBox*>(layer);
      QVERIFY2(box, layer);
      box->setChecked(false);
    }
    settle();
    // FrameView has no Q_OBJECT: found by name, cast by RTTI.
    auto* image = dynamic_cast<resectar::ui::FrameView*>(w.findChild<QWidget*>("check-image"));
    QVERIFY(image);
    const QImage none = image->frame();
    const auto frames = resectar::reg::CheckFrames(demo);
    QVERIFY(!frames.empty());
    const cv::Mat keyframe = cv::imread((demo / "keyframes" / "images" / resectar::recon::KeyframeImageName(frames[0])).string());
    QCOMPARE(none.width(), keyframe.cols);
    QCOMPARE(Differing(none, keyframe, 4), 0);
    w.findChild<QCheckBox*>("layer-registered-organ")->setChecked(true);
    settle();
    const QImage organ = image->frame();
    const int changed = Differing(organ, none, 4);
    QVERIFY2(changed > 1000, qPrintable(QString::number(changed)));
  }

  // Live AR played through the GUI against headless tracking of the same video (measured).
  void LiveFpsAgainstHeadless() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo, fs::path(tmp.path().toStdString()) / "case");
    resectar::pipeline::AcceptRegistration(c);
    // Headless: the Tracker and the OverlayRenderer on every frame, as the GUI's loop does.
    // Alternated with the GUI three times (this machine's load varies); medians compared.
    const auto live = resectar::track::LoadLiveCase(c);
    resectar::track::Tracker tracker(resectar::track::BuildCaseDatabase(c, live, {}), live.camera);
    resectar::guide::OverlayRenderer renderer(live.scene, live.camera);
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.ShowStep("live"));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    w.Live()->SetRealTime(false);  // as fast as it tracks, like `track`
    std::vector<double> headless, gui, age, stall;
    int n = 0;
    resectar::ui::LiveStats stats;
    for (int rep = 0; rep < 3; ++rep) {
      auto video = resectar::io::VideoReader::OpenFile(c / resectar::io::LoadCase(c).live_video);
      tracker.Reset();
      cv::Mat frame;
      n = 0;
      QElapsedTimer t;
      t.start();
      while (video.Read(&frame)) {
        const auto r = tracker.Track(frame);
        cv::Mat out = frame.clone();
        renderer.Draw(&out, r.camera_from_reference, {r.status == resectar::track::TrackStatus::kTracking, ""});
        ++n;
      }
      headless.push_back(n / (t.nsecsElapsed() / 1e9));
      StallMeter stalls;
      QVERIFY(w.Live()->Start());
      RunEventLoopUntil([&] { return w.Live()->stats().finished; }, 120000);
      QTest::qWait(50);
      stats = w.Live()->stats();
      w.Live()->Stop();
      QCOMPARE(stats.processed, n);
      QVERIFY(stats.presented > 0);
      gui.push_back(stats.fps);
      age.push_back(stats.age_max_ms);
      stall.push_back(stalls.max_ms());
    }
    auto median = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      return v[v.size() / 2];
    };
    qInfo("Live AR: %.1f fps in the GUI (median of 3; %d frames, %d painted in the last run) against %.1f fps headless "
          "(track + composite); GUI/headless %.2f; frame age max %.0f ms; event-loop stall max %.1f ms; GUI thread per "
          "painted frame %.2f ms mean, %.1f ms max",
          median(gui), stats.processed, stats.presented, median(headless), median(gui) / median(headless), median(age),
          median(stall), stats.present_ms_total / std::max(1, stats.presented), stats.present_ms_max);
  }

  // Issue 10: a session recorded in Live AR — a marker dot clicked on the organ, a layer turned
  // off mid-run, a note — replays frame for frame identical to what was painted (the recorded
  // fingerprints), and the Replay step shows it: the replayed frames, the events on the timeline,
  // jump to an event, play at a speed, other visualisations; a study file's table.
  void RecordInLiveAndReplay() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo, fs::path(tmp.path().toStdString()) / "case");
    resectar::pipeline::AcceptRegistration(c);
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.ShowStep("live"));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    resectar::ui::LivePage* live = w.Live();
    live->SetRealTime(false);
    w.findChild<QPushButton*>("record")->click();  // starts the video, recording
    QVERIFY(live->recording());
    // Pause on a confidently tracked frame, click the organ under its registered centroid.
    int index = -1;
    Eigen::Isometry3d pose;
    RunEventLoopUntil([&] {
      const bool confident = live->ShownFrame(&index, &pose);
      if (confident && index >= 20 && !live->stats().finished) live->TogglePause();
      return (confident && index >= 20) || live->stats().finished;
    }, 60000);
    QTest::qWait(200);
    QCoreApplication::processEvents();
    // The frame on screen once paused may be one past the confident one: step on until it is.
    for (int k = 0; k < 60 && !live->ShownFrame(&index, &pose) && !live->stats().finished; ++k) {
      live->TogglePause();
      QTest::qWait(15);
      live->TogglePause();
      QTest::qWait(150);
    }
    QVERIFY2(live->ShownFrame(&index, &pose), "no confident frame to mark");
    const auto scene = resectar::track::LoadLiveCase(c);
    const Eigen::Vector3d centre = scene.scene.tumours[0].tumour.V.colwise().mean().transpose();
    const Eigen::Vector3d x = pose * centre;
    const Eigen::Vector2d px(scene.camera.fx() * x.x() / x.z() + scene.camera.cx(), scene.camera.fy() * x.y() / x.z() + scene.camera.cy());
    const QRect r = live->view()->ImageRect();
    const QPoint at(r.left() + static_cast<int>((px.x() + 0.5) * r.width() / scene.camera.width),
                    r.top() + static_cast<int>((px.y() + 0.5) * r.height() / scene.camera.height));
    QTest::mouseClick(live->view(), Qt::LeftButton, Qt::NoModifier, at);
    QVERIFY(live->AddNote("marked T1"));
    auto* legend = w.findChild<QCheckBox*>("option-legend");
    QVERIFY(legend);
    legend->click();  // a layer change while recording
    live->TogglePause();
    RunEventLoopUntil([&] { return live->stats().finished; }, 120000);
    QTest::qWait(100);
    QCoreApplication::processEvents();
    QVERIFY(!live->recording());
    const fs::path session = live->session_dir();
    QVERIFY(!session.empty());
    const auto recorded = resectar::track::ReadSession(session);
    QVERIFY(!recorded.cut_short);
    QCOMPARE(static_cast<int>(recorded.frames.size()), live->stats().processed);
    QCOMPARE(static_cast<int>(recorded.markers.size()), 1);
    QVERIFY2(recorded.markers[0].ring_distance_mm >= 0, "the marker has no distance to a ring");
    QVERIFY(recorded.markers[0].frame > index);  // drawn from the next frame on
    int settings = 0, notes = 0;
    for (const auto& e : recorded.events) {
      settings += e.type == "settings";
      notes += e.type == "note";
    }
    QCOMPARE(settings, 2);  // the start and the legend turned off
    QCOMPARE(notes, 1);
    std::printf("GUI session: %zu frames, marker on T1 %.1f mm from the ring (%s)\n", recorded.frames.size(),
                recorded.markers[0].ring_distance_mm, recorded.markers[0].tumour.c_str());
    // Replayed as recorded: every frame identical to what the Live step painted.
    resectar::track::ReplayOptions ro;
    ro.session = session.string();
    ro.frames = {recorded.markers[0].frame + 1};
    const auto replay = resectar::pipeline::RunReplay(ro);
    QVERIFY2(replay.ok(), replay.message.c_str());
    QCOMPARE(replay.metrics["frames_identical"].get<int>(), static_cast<int>(recorded.frames.size()));
    // The Replay step.
    QVERIFY(w.ShowStep("replay"));
    resectar::ui::ReplayPage* page = w.Replay();
    page->SetCase(c);
    QCOMPARE(page->rows(), static_cast<int>(recorded.frames.size()));
    int marker_event = -1;
    for (int i = 0; i < static_cast<int>(recorded.events.size()); ++i) {
      if (recorded.events[i].type == "marker") marker_event = i;
    }
    QVERIFY(page->JumpToEvent(marker_event));
    QCOMPARE(page->player()->session().frames[page->row()].frame, recorded.markers[0].frame);
    page->ShowRow(page->row() + 1);
    char png[64];
    std::snprintf(png, sizeof png, "frame_%06d.png", recorded.markers[0].frame + 1);
    const QImage expected = resectar::ui::ToQImage(cv::imread((session / "replay" / png).string()));
    QVERIFY(page->view()->frame() == expected);
    page->SetVisualisation(resectar::track::ReplayVisualisation::kNone);
    QVERIFY(!(page->view()->frame() == expected));
    page->SetSpeed(4.0);
    const int from = page->row();
    page->Play();
    QTest::qWait(400);
    page->Pause();
    QVERIFY2(page->row() > from, qPrintable(QString("%1 -> %2").arg(from).arg(page->row())));
    // A study file of two cases.
    const fs::path study = fs::path(tmp.path().toStdString()) / "study.json";
    resectar::base::WriteFileAtomic(study, R"({"schema_version": 1, "tumours": [
      {"case": "case", "tumour": "T1", "group": "AR", "outcome": "negative"},
      {"case": "case", "tumour": "T2", "group": "non-AR", "outcome": "contact"}]})");
    QCOMPARE(QString::fromStdString(page->OpenStudy(study)), QString());
    QCOMPARE(w.findChild<QTableWidget*>("study-table")->rowCount(), 2);
    QVERIFY(w.findChild<QLabel*>("study-info")->text().contains("Fisher's exact p = 1.0000"));
  }

  // One screenshot per step of the demo case (1600×900), each checked by known colours at known
  // places: the step bar, the selected step's highlight, and something of the step's own.
  void ScreenshotsOfEveryStep() {
    const fs::path demo = DemoCase();
    if (demo.empty()) QSKIP("RESECTAR_DEMO_CASE is not set (the gui_live test sets it)");
    QTemporaryDir tmp;
    const fs::path c = CopyCase(demo, fs::path(tmp.path().toStdString()) / "resectar-demo");
    resectar::pipeline::AcceptRegistration(c);
    const int live_frame = ColdTrackedFrame(c);
    {  // A recorded session of 60 frames for the Replay step.
      resectar::track::TrackCaseOptions record;
      record.record = true;
      record.max_frames = 60;
      QVERIFY(resectar::pipeline::RunTrack(c, record).ok());
    }
    const QByteArray out_env = qgetenv("RESECTAR_SCREENSHOT_DIR");
    const fs::path out = out_env.isEmpty() ? fs::path(tmp.path().toStdString()) : fs::path(out_env.toStdString());
    fs::create_directories(out);
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    auto* steps = w.findChild<QListWidget*>("steps");
    QVERIFY(steps);
    const struct {
      const char* step;
      const char* view;
    } shots[] = {{"case", ""},           {"prepare", "Model"},     {"reconstruct", "Keyframes"},
                 {"reconstruct", "Cloud and cameras"}, {"annotate", "Annotations"}, {"annotate", "Draw"},
                 {"ports", "Ports"},           {"register", "Convergence"},
                 {"replay", ""},
                 {"register", "Check images"}, {"register", "Residuals in 3D"}, {"live", ""}};
    for (const auto& s : shots) {
      QVERIFY2(w.ShowStep(s.step), s.step);
      if (*s.view) QVERIFY2(w.ShowView(s.step, s.view), s.view);
      if (std::string(s.step) == "live") w.Live()->ShowFrame(live_frame);
      if (std::string(s.step) == "replay") {
        w.Replay()->SetCase(c);
        w.Replay()->ShowRow(45);
      }
      QTest::qWait(150);
      QThreadPool::globalInstance()->waitForDone(30000);  // the views' background loads
      QTest::qWait(50);
      const QImage shot = w.grab().toImage();
      const std::string name = std::string("gui_") + s.step + (*s.view ? std::string("_") + s.view : "") + ".png";
      std::string file = name;
      for (char& ch : file) ch = ch == ' ' ? '_' : static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      QVERIFY(shot.save(QString::fromStdString((out / file).string())));
      QCOMPARE(shot.size(), QSize(1600, 900));
      if (std::string(s.step) != "live") QCOMPARE(shot.pixelColor(20, 880), QColor("#1f2a36"));
      const QRect item = steps->visualItemRect(steps->currentItem()).translated(InWindow(steps).topLeft());
      QCOMPARE(shot.pixelColor(item.left() + 4, item.center().y()), QColor("#2e86c1"));
      const std::string step = s.step, view = s.view;
      if (step == "prepare" || view == "Residuals in 3D" || view == "Cloud and cameras") {
        // The 3D view centres the scene: its middle is not the background gradient.
        const auto* v = w.Page(step)->views()->currentWidget();
        const QRect r = InWindow(v);
        const QColor centre = shot.pixelColor(r.center());
        const QColor corner = shot.pixelColor(r.left() + 5, r.bottom() - 5);
        QVERIFY2(centre != corner, qPrintable(QString::fromStdString(file) + ": the 3D view shows nothing"));
        if (step == "prepare") QVERIFY2(centre.red() > centre.blue() + 20, qPrintable(centre.name()));  // the organ's skin
      } else if (view == "Ports") {
        // The case's ports, one row each, with how they were obtained.
        auto* table = w.findChild<QTableWidget*>("ports-table");
        QVERIFY(table);
        QCOMPARE(table->rowCount(), static_cast<int>(resectar::io::ReadPorts(c / "ports.json").ports.size()));
        QVERIFY(!table->item(0, 1)->text().isEmpty());
      } else if (view == "Keyframes") {
        // Posed keyframes have a green border; when reconstruct posed them all, none is red (on the
        // FEM sample COLMAP poses 10 of 13: the unposed ones' red borders may be out of view).
        const QRect r = InWindow(w.Page(step)->views()->currentWidget());
        QVERIFY(FindColour(shot, r, QColor(46, 204, 113)).x() >= 0);
        const auto rec = nlohmann::json::parse(resectar::base::ReadFileBytes(demo / "reports" / "reconstruct.json"))["metrics"];
        if (rec["keyframes_posed"] == rec["keyframes_chosen"]) QVERIFY(FindColour(shot, r, QColor(231, 76, 60)).x() < 0);
      } else if (view == "Convergence") {
        const QRect r = InWindow(w.findChild<resectar::ui::ConvergencePlot*>("convergence"));
        QCOMPARE(shot.pixelColor(r.left() + 3, r.top() + 3), QColor(28, 33, 40));
        QVERIFY(FindColour(shot, r, QColor(231, 76, 60), 10).x() >= 0);  // the E_internal line
      } else if (view == "Check images") {
        const QRect r = InWindow(w.Page(step)->views()->currentWidget());
        QVERIFY(FindColour(shot, r, QColor(60, 230, 60), 12).x() >= 0);  // the registered outline
      } else if (step == "live") {
        // The frame is tracked: the status line is in the tracking green, without the NO OVERLAY red.
        const QRect r = InWindow(w.Live()->status());
        QVERIFY(FindColour(shot, r, QColor("#1e8449"), 20).x() >= 0);
        QVERIFY(FindColour(shot, r, QColor("#c0392b")).x() < 0);
      }
    }
  }

  void ScreenshotHasTheStepBarColour() {
    QTemporaryDir tmp;
    const fs::path c = MakeCase(tmp, "case");
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    const QImage shot = w.grab().toImage();
    QCOMPARE(shot.size(), QSize(1600, 900));
    // The step bar's background below the last step: #1f2a36.
    QCOMPARE(shot.pixelColor(20, 880), QColor("#1f2a36"));
    // The page area is Qt's window colour, not the bar's.
    QVERIFY(shot.pixelColor(1500, 880) != QColor("#1f2a36"));
  }
};

int main(int argc, char** argv) {
  resectar::ui::SetDefaultSurfaceFormat();
  QApplication app(argc, argv);
  QCoreApplication::setOrganizationName("ResectAR-tests");  // recent cases kept apart from a user's
  QCoreApplication::setApplicationName("gui-tests");
  GuiTest test;
  return QTest::qExec(&test, argc, argv);
}

#include "gui_test.moc"
