#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/log.h"
#include "core/base/options.h"
#include "core/base/process.h"
#include "core/base/progress.h"
#include "core/base/report.h"
#include "core/base/sha256.h"
#include "core/base/stats.h"
#include "core/base/thread_pool.h"
#include "tests/test_util.h"

namespace resectar::base {
namespace {

using test::TempDir;

TEST(Sha256, KnownVectors) {
  // FIPS 180-4 examples.
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(Sha256Hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(Sha256, FileMatchesBytes) {
  TempDir dir;
  const std::string bytes(200000, 'x');
  test::WriteBytes(dir / "f.bin", bytes);
  EXPECT_EQ(Sha256File(dir / "f.bin"), Sha256Hex(bytes));
  EXPECT_THROW(Sha256File(dir / "missing"), IoError);
}

TEST(FileUtil, AtomicWriteReplacesOnlyWhenComplete) {
  TempDir dir;
  const auto path = dir / "sub" / "out.txt";
  WriteFileAtomic(path, "first");
  EXPECT_EQ(ReadFileBytes(path), "first");
  WriteFileAtomic(path, "second");
  EXPECT_EQ(ReadFileBytes(path), "second");
  {
    AtomicFile f(path);
    std::ofstream(f.temp_path()) << "half";
    // Destroyed without Commit(): the original stays and no temporary is left behind.
  }
  EXPECT_EQ(ReadFileBytes(path), "second");
  int files = 0;
  for (const auto& e : fs::directory_iterator(path.parent_path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(FileUtil, ReadErrorsNameTheFile) {
  TempDir dir;
  try {
    ReadFileBytes(dir / "nope.stl");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.stl"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("not found"), std::string::npos);
  }
  EXPECT_THROW(ReadFileBytes(dir.path()), IoError);  // a folder
  test::WriteBytes(dir / "big", std::string(100, 'a'));
  EXPECT_THROW(ReadFileBytes(dir / "big", 10), IoError);
}

TEST(FileUtil, Extensions) {
  EXPECT_EQ(LowerExtension("a/b/Organ.STL"), "stl");
  EXPECT_EQ(LowerExtension("labels.nii.gz"), "nii.gz");
  EXPECT_EQ(LowerExtension("x.gz"), "gz");
  EXPECT_EQ(LowerExtension(".hidden"), "");
  EXPECT_TRUE(IsInside("/a/b/c", "/a/b"));
  EXPECT_TRUE(IsInside("/a/b", "/a/b"));
  EXPECT_FALSE(IsInside("/a/bc", "/a/b"));
  EXPECT_FALSE(IsInside("/a/b/../x", "/a/b"));
}

struct TestOptions {
  double spacing_mm = 6.0;  // grid spacing [mm]
  int levels = 6;
  bool Check() const {
    RESECTAR_CHECK_OPTION(spacing_mm > 0);
    RESECTAR_CHECK_OPTION(levels >= 1);
    return true;
  }
};

TEST(Options, CheckNamesTheFailedCondition) {
  TestOptions o;
  EXPECT_NO_THROW(CheckOptions(o, "grid"));
  o.levels = 0;
  try {
    CheckOptions(o, "grid");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "invalid grid options: requires levels >= 1");
  }
}

TEST(Progress, SubRangesMapAndCancel) {
  std::vector<double> seen;
  CancellationToken token;
  Progress p([&](double f, const std::string&) { seen.push_back(f); }, token);
  p.Report(0.5, "half");
  Progress child = p.Sub(0.5, 1.0);
  child.Report(0.5, "child half");
  child.Sub(0.0, 0.5).Report(1.0, "grandchild end");
  p.Report(std::nan(""), "nan is clamped");
  ASSERT_EQ(seen.size(), 4u);
  EXPECT_DOUBLE_EQ(seen[0], 0.5);
  EXPECT_DOUBLE_EQ(seen[1], 0.75);
  EXPECT_DOUBLE_EQ(seen[2], 0.75);
  EXPECT_DOUBLE_EQ(seen[3], 0.0);
  EXPECT_NO_THROW(child.ThrowIfCancelled());
  token.Cancel();
  EXPECT_TRUE(child.IsCancelled());  // copies share the token
  EXPECT_THROW(child.ThrowIfCancelled(), CancelledError);
}

TEST(ThreadPool, ParallelForCoversRangeAndRethrows) {
  ThreadPool pool(2);
  std::vector<int> hits(1000, 0);
  pool.ParallelFor(0, 1000, [&](std::ptrdiff_t i) { hits[i] += 1; });
  EXPECT_EQ(std::count(hits.begin(), hits.end(), 1), 1000);
  EXPECT_THROW(pool.ParallelFor(0, 100,
                                [](std::ptrdiff_t i) {
                                  if (i == 57) throw InputError("boom");
                                }),
               InputError);
  auto f = pool.Submit([] { return 42; });
  EXPECT_EQ(f.get(), 42);
}

// A ParallelFor from inside a task of the same pool, while another thread runs one too, on a
// one-worker pool: each caller must finish its range alone (this deadlocked when a caller waited
// for a helper queued behind the busy worker).
TEST(ThreadPool, NestedParallelForOnABusyOneWorkerPoolFinishes) {
  ThreadPool pool(1);
  std::atomic<int> inner{0}, outer{0};
  auto task = pool.Submit([&] {
    pool.ParallelFor(0, 64, [&](std::ptrdiff_t) { ++inner; });
    return 1;
  });
  pool.ParallelFor(0, 64, [&](std::ptrdiff_t) { ++outer; });
  ASSERT_EQ(task.wait_for(std::chrono::seconds(30)), std::future_status::ready) << "nested ParallelFor deadlocked";
  EXPECT_EQ(task.get(), 1);
  EXPECT_EQ(inner.load(), 64);
  EXPECT_EQ(outer.load(), 64);
}

TEST(Process, CapturesOutputAndExitCode) {
  ProcessOptions o;
  o.argv = {"sh", "-c", "echo hello; echo oops >&2; exit 3"};
  std::vector<std::string> lines;
  o.on_line = [&](const std::string& l) { lines.push_back(l); };
  const ProcessResult r = RunProcess(o);
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_FALSE(r.ok());
  EXPECT_NE(r.output.find("hello"), std::string::npos);
  EXPECT_NE(r.output.find("oops"), std::string::npos);
  EXPECT_EQ(lines.size(), 2u);
}

TEST(Process, ArgumentsAreNotInterpretedByAShell) {
  ProcessOptions o;
  o.argv = {"echo", "$HOME; rm -rf /nothing"};
  const ProcessResult r = RunProcess(o);
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.output, "$HOME; rm -rf /nothing\n");
}

TEST(Process, TimeoutKillsTheProgram) {
  ProcessOptions o;
  o.argv = {"sleep", "30"};
  o.timeout_s = 0.3;
  const ProcessResult r = RunProcess(o);
  EXPECT_TRUE(r.timed_out);
  EXPECT_FALSE(r.ok());
  EXPECT_LT(r.elapsed_s, 10.0);  // a bound on a hang, not a speed requirement
}

TEST(Process, MissingProgramNamesTheDebianPackage) {
  ProcessOptions o;
  o.argv = {"resectar-no-such-program", "--help"};
  o.debian_package = "colmap";
  try {
    RunProcess(o);
    FAIL();
  } catch (const ExternalProgramError& e) {
    EXPECT_NE(std::string(e.what()).find("resectar-no-such-program"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("apt-get install colmap"), std::string::npos);
  }
}

TEST(Log, SinksReceiveTheirLevels) {
  std::vector<std::string> warnings, all;
  const int a = AddLogSink([&](LogLevel, const std::string& m) { warnings.push_back(m); },
                           LogLevel::kWarning);
  const int b = AddLogSink([&](LogLevel, const std::string& m) { all.push_back(m); },
                           LogLevel::kDebug);
  LogInfo() << "n = " << 3;
  LogWarning() << "careful";
  RemoveLogSink(a);
  RemoveLogSink(b);
  LogWarning() << "unheard";
  EXPECT_EQ(warnings, std::vector<std::string>{"careful"});
  EXPECT_EQ(all, (std::vector<std::string>{"n = 3", "careful"}));
}

TEST(Report, RoundTripAndDistribution) {
  TempDir dir;
  test::WriteBytes(dir / "in.txt", "data");
  Report r;
  r.command = "prepare";
  r.options = {{"spacing_mm", 6.0}};
  r.inputs.push_back(RecordFile(dir.path(), dir / "in.txt"));
  r.metrics["error_mm"] = Distribution({3.0, 1.0, 2.0, 4.0, 5.0});
  r.metrics["tets"] = 120;
  WriteReport(dir.path(), r);
  const Report back = ReadReport(dir.path(), "prepare");
  EXPECT_EQ(back.command, "prepare");
  EXPECT_EQ(back.status, "ok");
  EXPECT_EQ(back.version, Version());
  ASSERT_EQ(back.inputs.size(), 1u);
  EXPECT_EQ(back.inputs[0].path, "in.txt");
  EXPECT_EQ(back.inputs[0].sha256, Sha256Hex("data"));
  EXPECT_DOUBLE_EQ(back.metrics["error_mm"]["median"].get<double>(), 3.0);
  EXPECT_DOUBLE_EQ(back.metrics["error_mm"]["max"].get<double>(), 5.0);
  EXPECT_NEAR(back.metrics["error_mm"]["p95"].get<double>(), 4.8, 1e-12);
  EXPECT_TRUE(back.metrics["tets"].is_number_integer());
}

TEST(Report, StaleInputsAreFound) {
  TempDir dir;
  test::WriteBytes(dir / "preop" / "organ.stl", "organ v1");
  test::WriteBytes(dir / "model" / "fem.vtu", "fem");
  Report prepare;
  prepare.command = "prepare";
  prepare.inputs.push_back(RecordFile(dir.path(), dir / "preop" / "organ.stl"));
  prepare.outputs.push_back(RecordFile(dir.path(), dir / "model" / "fem.vtu"));
  WriteReport(dir.path(), prepare);
  EXPECT_TRUE(FindStaleInputs(dir.path(), {"model/fem.vtu"}).empty());
  // The organ changes after `prepare` ran: the model built from it is stale.
  test::WriteBytes(dir / "preop" / "organ.stl", "organ v2");
  auto w = FindStaleInputs(dir.path(), {"model/fem.vtu"});
  ASSERT_EQ(w.size(), 1u);
  EXPECT_NE(w[0].find("preop/organ.stl"), std::string::npos);
  EXPECT_NE(w[0].find("rerun `prepare`"), std::string::npos);
  // The output itself edited by hand.
  test::WriteBytes(dir / "model" / "fem.vtu", "edited");
  EXPECT_EQ(FindStaleInputs(dir.path(), {"model/fem.vtu"}).size(), 2u);
  // Inputs no stage produced are not judged.
  EXPECT_TRUE(FindStaleInputs(dir.path(), {"preop/organ.stl"}).empty());
}

TEST(Quantile, OneDefinitionForEveryReport) {
  // Linear interpolation between order statistics (NumPy's default).
  EXPECT_DOUBLE_EQ(Median({3, 1, 2}), 2.0);
  EXPECT_DOUBLE_EQ(Median({4, 1, 3, 2}), 2.5);
  std::vector<double> v;
  for (int i = 1; i <= 21; ++i) v.push_back(i);
  EXPECT_DOUBLE_EQ(Quantile(v, 0.95), 20.0);
  EXPECT_DOUBLE_EQ(Quantile({0, 10}, 0.25), 2.5);
  EXPECT_DOUBLE_EQ(Quantile({5}, 0.99), 5.0);
  EXPECT_DOUBLE_EQ(Quantile({1, std::nan(""), 3}, 0.5), 2.0);  // non-finite values ignored
  EXPECT_DOUBLE_EQ(Quantile({}, 0.5), 0.0);
  // The reports' distribution agrees with it.
  const nlohmann::json d = Distribution(v);
  EXPECT_DOUBLE_EQ(d["median"].get<double>(), 11.0);
  EXPECT_DOUBLE_EQ(d["p95"].get<double>(), 20.0);
  EXPECT_DOUBLE_EQ(d["max"].get<double>(), 21.0);
}

}  // namespace
}  // namespace resectar::base
