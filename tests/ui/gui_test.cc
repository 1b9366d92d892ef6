// The workstation under Xvfb (CTest label `gui`, QtTest): step gating on a fresh case and what
// each step says is missing, Prepare run through the GUI's page giving the CLI's model package
// byte for byte, a cancelled run leaving the earlier model, and the window's screenshot checked
// by a known colour at a known pixel.
#include <filesystem>

#include <QApplication>
#include <QImage>
#include <QtTest/QtTest>

#include "core/base/file_util.h"
#include "core/base/sha256.h"
#include "core/pipeline/stages.h"
#include "ui/gui.h"
#include "ui/main_window.h"
#include "ui/stage_page.h"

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
