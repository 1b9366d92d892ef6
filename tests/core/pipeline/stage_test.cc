// The stage layer (core/pipeline): what the command line and the GUI both rely on — a stage's
// own elapsed time in its report, relative case paths, failures of any kind reported, and a
// cancelled stage that leaves the earlier results and report as they were.
#include <chrono>
#include <thread>

#include <gtest/gtest.h>

#include "core/base/file_util.h"
#include "core/base/report.h"
#include "core/base/sha256.h"
#include "core/pipeline/stages.h"
#include "tests/test_util.h"

namespace resectar::pipeline {
namespace {

using test::TempDir;

// A pre-operative-only phantom (small files, a second to make).
fs::path SmallCase(const TempDir& dir) {
  phantom::PhantomOptions o;
  o.deformation_model = resectar::phantom::PhantomOptions::DeformationModel::kAnalytic;  // some deformation, in seconds
  o.preop_only = true;
  const StageResult r = pipeline::RunPhantom(dir / "case", o);
  EXPECT_TRUE(r.ok()) << r.message;
  return dir / "case";
}

TEST(Stage, PrepareReportsItsOwnTimeAndWorksFromARelativePath) {
  TempDir dir;
  const fs::path c = SmallCase(dir);
  const fs::path cwd = fs::current_path();
  fs::current_path(dir.path());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // time that is not the stage's
  const auto t0 = std::chrono::steady_clock::now();
  const StageResult r = pipeline::RunPrepare("case", {});
  const double outside = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  fs::current_path(cwd);
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(r.case_dir, fs::absolute(c).lexically_normal());
  const base::Report report = base::ReadReport(c, "prepare");
  EXPECT_EQ(report.status, r.warnings.empty() ? "ok" : "warning");
  EXPECT_LE(report.elapsed_s, outside + 1e-6);
  EXPECT_GT(report.elapsed_s, 0.0);
  // Inputs and outputs are case-relative, hashed.
  ASSERT_FALSE(report.inputs.empty());
  for (const auto& f : report.inputs) EXPECT_NE(f.path.front(), '/') << f.path;
  EXPECT_TRUE(fs::exists(c / "model" / "model.json"));
  EXPECT_EQ(report.options["mesher"], "grid");
}

TEST(Stage, BadOptionsAndBadInputAreFailedResultsWithAReport) {
  TempDir dir;
  const fs::path c = SmallCase(dir);
  prep::PrepareOptions o;
  o.spacing_mm = 0.1;
  const StageResult r = pipeline::RunPrepare(c, o);
  EXPECT_EQ(r.status, StageStatus::kFailed);
  EXPECT_NE(r.message.find("--spacing: must be in [0.5, 50] mm"), std::string::npos) << r.message;
  EXPECT_EQ(base::ReadReport(c, "prepare").status, "failed");
  EXPECT_FALSE(fs::exists(c / "model"));
  // Not a case: a failed result naming the folder, and nothing written there.
  const StageResult none = pipeline::RunPrepare(dir / "nowhere", {});
  EXPECT_EQ(none.status, StageStatus::kFailed);
  EXPECT_NE(none.message.find("nowhere"), std::string::npos);
  EXPECT_TRUE(none.report.empty());
  EXPECT_FALSE(fs::exists(dir / "nowhere"));
  // A malformed ports.json is named by reconstruct (it was silently ignored once).
  base::WriteFileAtomic(c / "ports.json", "{\"schema_version\": 1, \"ports\": [{\"name\": 3}]");
  const StageResult rr = pipeline::RunReconstruct(c, {});
  EXPECT_EQ(rr.status, StageStatus::kFailed);
  EXPECT_NE(rr.message.find("ports.json"), std::string::npos) << rr.message;
}

TEST(Stage, ACancelledStageLeavesTheEarlierResultAndReport) {
  TempDir dir;
  const fs::path c = SmallCase(dir);
  ASSERT_TRUE(pipeline::RunPrepare(c, {}).ok());
  const std::string model = base::Sha256File(c / "model" / "model.json");
  const std::string report = base::ReadFileBytes(c / "reports" / "prepare.json");
  base::CancellationToken cancel;
  prep::PrepareOptions finer;
  finer.spacing_mm = 4.0;
  const StageResult r = pipeline::RunPrepare(
      c, finer, [&](double f, const std::string&) { if (f > 0.2) cancel.Cancel(); }, cancel);
  EXPECT_EQ(r.status, StageStatus::kCancelled);
  EXPECT_TRUE(r.report.empty());
  EXPECT_EQ(base::Sha256File(c / "model" / "model.json"), model);
  EXPECT_EQ(base::ReadFileBytes(c / "reports" / "prepare.json"), report);
  for (const auto& e : fs::directory_iterator(c)) {
    EXPECT_EQ(e.path().filename().string().find(".staging-"), std::string::npos) << e.path();
  }
}

TEST(Stage, EffectiveOptionsComeFromTheDeclaration) {
  reg::CaseRegisterOptions o;
  o.solver.terms = reg::Terms::kPoints;
  o.solver.deformable = false;
  const nlohmann::json j = base::EffectiveOptions(o, "register");
  EXPECT_EQ(j["terms"], "points");
  EXPECT_EQ(j["scale"], "auto");
  EXPECT_EQ(j["rigid"], true);
  EXPECT_EQ(j["levels"], reg::RegisterOptions{}.levels);
}

}  // namespace
}  // namespace resectar::pipeline
