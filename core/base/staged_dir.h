// Crash-safe replacement of result folders (DESIGN.md §2, "Inputs are never modified in place";
// issue 8). A stage writes its new result into a staging folder beside the final one and commits
// it; a reader sees the old result or the new one, complete, never none and never a mixture:
//
//  - Each staging folder gets a marker file `.resectar-commit` holding the transaction's id.
//  - A journal `.resectar-commit-<stage>-<name>.json` is written (atomically) beside the first
//    final folder, listing every (final, staging) pair.
//  - Each final folder is swapped with its staging folder by renameat2(RENAME_EXCHANGE): the
//    path always names a complete folder. Where the file system cannot exchange, the old folder
//    is renamed aside first (a moment without the folder; the journal finishes it).
//  - The staging folders, which now hold the old results, are removed, then the markers of the
//    final folders, then the journal.
//
// A process killed at any instant (SIGKILL: no destructor runs) leaves either no journal (the
// old results stand; a left-over staging folder is swept later) or a journal that
// RecoverInterruptedCommits rolls forward: a pair whose final folder carries the id is done, one
// whose staging folder carries it is swapped. Every stage calls it on the case before it reads
// anything (pipeline::OpenCase), so "the next run of any command on the case" finishes the
// commit. A failure or exception before Commit() removes the staging folders (RAII).
//
// Fault injection for tests: RESECTAR_FAULT=<stage>:<point>, point one of before-commit
// (staging written, no journal yet), mid-commit (journal written, the first pair swapped) and
// after-commit (every pair swapped, old copies and journal not yet removed), makes the process
// SIGKILL itself there.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace resectar::base {

namespace fs = std::filesystem;

class ResultTransaction {
 public:
  // `stage` names the transaction in the journal and for RESECTAR_FAULT ("prepare").
  explicit ResultTransaction(std::string stage);
  ~ResultTransaction();
  ResultTransaction(const ResultTransaction&) = delete;
  ResultTransaction& operator=(const ResultTransaction&) = delete;

  // Registers `final_dir` (absolute or relative to the working directory) and returns its new,
  // empty staging folder, a hidden sibling. Throws IoError when it cannot be created.
  fs::path Stage(const fs::path& final_dir);
  // The staging folder of a registered final folder.
  const fs::path& staging(std::size_t i) const { return entries_[i].staging; }
  // Swaps every staged folder in. Throws IoError (and undoes what it swapped) when a rename
  // fails; after a successful return the old results are gone.
  void Commit();
  // Drops the staging folders without committing (also what the destructor does).
  void Abort();

 private:
  struct Entry {
    fs::path final_dir;
    fs::path staging;
  };
  std::string stage_;
  std::string id_;
  std::vector<Entry> entries_;
  bool done_ = false;
};

// Finishes every commit that was interrupted in `folder` (journals found there) and sweeps
// staging folders left by processes that are gone. Returns one line per thing it did, for the
// log. Throws IoError when a journal is unreadable or a swap fails.
// `only_for`: just the journals and staging folders of that entry of `folder` (a case's own
// commit, such as phantom's, lives in the case's parent).
std::vector<std::string> RecoverInterruptedCommits(const fs::path& folder, const std::string& only_for = "");

// For RESECTAR_FAULT: SIGKILLs the process when the variable names this stage and point.
void FaultPoint(const std::string& stage, const std::string& point);

}  // namespace resectar::base
