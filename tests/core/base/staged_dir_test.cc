// Crash-safe result folders (base::ResultTransaction): a reader sees the old result or the new
// one, never none; an abandoned transaction leaves the old one; an interrupted commit is
// finished by RecoverInterruptedCommits. The SIGKILL points are tested on the real commands
// (tests/app/kill_test.sh).
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>

#include <gtest/gtest.h>

#include "core/base/error.h"
#include "core/base/file_util.h"
#include "core/base/staged_dir.h"
#include "tests/test_util.h"

namespace resectar::base {
namespace {

using test::TempDir;

std::string Read(const fs::path& p) { return ReadFileBytes(p); }

std::vector<std::string> Entries(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(ResultTransaction, CommitReplacesEveryFolderAndLeavesNothingBehind) {
  TempDir dir;
  test::WriteBytes(dir / "a" / "f.txt", "old a");
  {
    ResultTransaction tx("test");
    test::WriteBytes(tx.Stage(dir / "a") / "f.txt", "new a");
    test::WriteBytes(tx.Stage(dir / "b") / "g.txt", "new b");
    EXPECT_EQ(Read(dir / "a" / "f.txt"), "old a");  // nothing visible before the commit
    tx.Commit();
  }
  EXPECT_EQ(Read(dir / "a" / "f.txt"), "new a");
  EXPECT_EQ(Read(dir / "b" / "g.txt"), "new b");
  EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"a", "b"}));
}

TEST(ResultTransaction, WithoutCommitTheOldResultStaysAndStagingIsRemoved) {
  TempDir dir;
  test::WriteBytes(dir / "model" / "m.json", "old");
  try {
    ResultTransaction tx("test");
    test::WriteBytes(tx.Stage(dir / "model") / "m.json", "half");
    throw IoError("x", "disk full");
  } catch (const IoError&) {
  }
  EXPECT_EQ(Read(dir / "model" / "m.json"), "old");
  EXPECT_EQ(Entries(dir.path()), std::vector<std::string>{"model"});
}

// A child process commits with RESECTAR_FAULT set and is killed at that point; the parent then
// sees a complete old or new folder, and after recovery the new one and no debris.
void KilledCommit(const fs::path& dir, const char* point) {
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::setenv("RESECTAR_FAULT", (std::string("test:") + point).c_str(), 1);
    ResultTransaction tx("test");
    test::WriteBytes(tx.Stage(dir / "a") / "f.txt", "new a");
    test::WriteBytes(tx.Stage(dir / "b") / "g.txt", "new b");
    tx.Commit();
    std::_Exit(0);  // not reached
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status)) << point;
  EXPECT_EQ(WTERMSIG(status), SIGKILL) << point;
}

TEST(ResultTransaction, AKillAtAnyPointLeavesOldOrNewAndRecoveryFinishes) {
  for (const char* point : {"before-commit", "mid-commit", "after-commit"}) {
    TempDir dir;
    test::WriteBytes(dir / "a" / "f.txt", "old a");
    test::WriteBytes(dir / "b" / "g.txt", "old b");
    KilledCommit(dir.path(), point);
    // Each folder is complete, old or new, right after the kill.
    for (const auto& [folder, file] : {std::pair{"a", "f.txt"}, std::pair{"b", "g.txt"}}) {
      const std::string v = Read(dir / folder / file);
      EXPECT_TRUE(v == std::string("old ") + folder || v == std::string("new ") + folder) << point << ": " << v;
    }
    const auto done = RecoverInterruptedCommits(dir.path());
    const bool committed = std::string(point) != "before-commit";
    EXPECT_EQ(Read(dir / "a" / "f.txt"), committed ? "new a" : "old a") << point;
    EXPECT_EQ(Read(dir / "b" / "g.txt"), committed ? "new b" : "old b") << point;
    EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"a", "b"})) << point;
    EXPECT_FALSE(done.empty()) << point;
    EXPECT_TRUE(RecoverInterruptedCommits(dir.path()).empty()) << point;  // idempotent
  }
}

TEST(ResultTransaction, AFolderThatDidNotExistAppearsWhole) {
  TempDir dir;
  ResultTransaction tx("test");
  test::WriteBytes(tx.Stage(dir / "new") / "x.txt", "x");
  tx.Commit();
  EXPECT_EQ(Read(dir / "new" / "x.txt"), "x");
}

TEST(ResultTransaction, AnUnreadableJournalIsAnErrorNamingIt) {
  TempDir dir;
  test::WriteBytes(dir / ".resectar-commit-test-a.json", "{broken");
  try {
    RecoverInterruptedCommits(dir.path());
    FAIL() << "no error";
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find(".resectar-commit-test-a.json"), std::string::npos);
  }
}

}  // namespace
}  // namespace resectar::base
