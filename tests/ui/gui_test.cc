// The workstation under Xvfb (CTest label `gui`, QtTest): step gating on a fresh case and what
// each step says is missing, Prepare run through the GUI's page giving the CLI's model package
// byte for byte, a cancelled run leaving the earlier model, and the window's screenshot checked
// by a known colour at a known pixel.
#include <filesystem>

#include <QApplication>
#include <QImage>
#include <QCheckBox>
#include <QLabel>
#include <QtTest/QtTest>

#include "core/base/file_util.h"
#include "core/base/sha256.h"
#include "core/pipeline/stages.h"
#include "ui/gui.h"
#include "ui/main_window.h"
#include "ui/live_page.h"
#include "ui/stage_page.h"
#include "core/io/case_manifest.h"
#include "core/io/video.h"
#include "core/track/live.h"

namespace fs = std::filesystem;
using resectar::ui::MainWindow;
using resectar::ui::StagePage;

namespace {

// A pre-operative-only phantom (no videos): Prepare can run, Reconstruct cannot.
fs::path MakeCase(const QTemporaryDir& tmp, const char* name) {
  resectar::phantom::PhantomOptions o;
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
    QVERIFY(!w.StepEnabled("replay"));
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
    const fs::path c = demo.toStdString();
    MainWindow w;
    QVERIFY(w.OpenCase(c));
    QVERIFY(w.ShowStep("live"));
    w.show();
    QVERIFY(QTest::qWaitForWindowExposed(&w));
    const auto shown = w.Live()->ShowFrame(30);
    QCOMPARE(shown.tracked.status, resectar::track::TrackStatus::kTracking);
    // An independent tracker and renderer on the same frame.
    const auto live = resectar::track::LoadLiveCase(c);
    resectar::track::Tracker tracker(resectar::track::BuildCaseDatabase(c, live, {}), live.camera);
    resectar::guide::OverlayRenderer renderer(live.scene, live.camera);
    auto video = resectar::io::VideoReader::OpenFile(c / resectar::io::LoadCase(c).live_video);
    video.Seek(30);
    cv::Mat frame;
    QVERIFY(video.Read(&frame));
    const auto tracked = tracker.Track(frame);
    cv::Mat expected = frame.clone();
    renderer.Draw(&expected, tracked.camera_from_reference, {true, resectar::track::StatusText(tracked)});
    const QImage img = w.Live()->view()->frame();
    QCOMPARE(img.width(), expected.cols);
    QCOMPARE(img.height(), expected.rows);
    int differing = 0;
    for (int y = 0; y < expected.rows; y += 3)
      for (int x = 0; x < expected.cols; x += 3) {
        const cv::Vec3b e = expected.at<cv::Vec3b>(y, x);
        const QColor q = img.pixelColor(x, y);
        differing += q.red() != e[2] || q.green() != e[1] || q.blue() != e[0];
      }
    QCOMPARE(differing, 0);
    // On screen, scaled to fit: the centre of the drawn image shows the frame's centre.
    const QRect r = w.Live()->view()->ImageRect();
    QVERIFY(r.width() > 0);
    const QImage screen = w.Live()->view()->grab().toImage();
    const QColor on_screen = screen.pixelColor(r.center());
    const QColor source = img.pixelColor(img.width() / 2, img.height() / 2);
    QVERIFY(std::abs(on_screen.red() - source.red()) < 40 && std::abs(on_screen.green() - source.green()) < 40);
    // The display cost of a frame on the GUI thread (measured, not asserted): painting the
    // QImage scaled (the worker thread makes the QImage; its copy is timed apart).
    const QImage ready = QImage(expected.data, expected.cols, expected.rows, static_cast<int>(expected.step),
                                QImage::Format_BGR888).copy();
    QElapsedTimer t;
    t.start();
    for (int i = 0; i < 30; ++i) {
      w.Live()->view()->SetFrame(ready);
      w.Live()->view()->repaint();
    }
    const double paint_ms = t.nsecsElapsed() / 1e6 / 30;
    t.restart();
    for (int i = 0; i < 30; ++i) {
      const QImage copy = QImage(expected.data, expected.cols, expected.rows, static_cast<int>(expected.step),
                                 QImage::Format_BGR888).copy();
      Q_UNUSED(copy);
    }
    qInfo("display cost: %.2f ms per 1280x720 frame painted scaled to %dx%d on the GUI thread; the QImage copy "
          "on the worker %.2f ms", paint_ms, r.width(), r.height(), t.nsecsElapsed() / 1e6 / 30);

    // A layer toggle: without the organ's wireframe the view shows what a renderer without it draws.
    auto* wire = w.Live()->findChild<QCheckBox*>("option-organ-wireframe");
    QVERIFY(wire && wire->isChecked());
    wire->setChecked(false);
    const auto again = w.Live()->ShowFrame(30);
    resectar::guide::OverlayOptions no_wire;
    no_wire.organ_wireframe = false;
    resectar::guide::OverlayRenderer plain(live.scene, live.camera, no_wire);
    cv::Mat expected_plain = frame.clone();
    plain.Draw(&expected_plain, again.tracked.camera_from_reference, {true, resectar::track::StatusText(again.tracked)});
    const QImage img2 = w.Live()->view()->frame();
    int differ_plain = 0, differ_first = 0;
    for (int y = 0; y < expected.rows; y += 3)
      for (int x = 0; x < expected.cols; x += 3) {
        const cv::Vec3b e = expected_plain.at<cv::Vec3b>(y, x);
        const QColor q = img2.pixelColor(x, y);
        differ_plain += q.red() != e[2] || q.green() != e[1] || q.blue() != e[0];
        differ_first += img2.pixelColor(x, y) != img.pixelColor(x, y);
      }
    QCOMPARE(differ_plain, 0);
    QVERIFY(differ_first > 100);  // the wireframe is gone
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
