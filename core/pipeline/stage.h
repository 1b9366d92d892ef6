// The stage layer shared by the command line (app/) and the GUI (ui/) (DESIGN.md §1, issue 8):
// one Run<Stage>(case, options, progress, cancel) → StageResult per stage (stages.h). A stage
// run opens the case (absolute path, interrupted commits finished, manifest validated), logs
// into CASE/logs/<stage>-<UTC>.log, warns about stale inputs, runs the core algorithm, and
// writes CASE/reports/<stage>.json with the stage's own elapsed time — for a failure too,
// whatever was thrown (base::Error, cv::Exception, JSON errors). A cancelled stage writes no
// report and leaves the case's earlier results as they were.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/progress.h"
#include "core/base/report.h"
#include "core/io/case_manifest.h"

namespace resectar::pipeline {

namespace fs = std::filesystem;

enum class StageStatus { kOk, kWarning, kFailed, kCancelled };
// "ok", "warning", "failed", "cancelled" (the reports' status field).
const char* ToString(StageStatus s);

struct StageResult {
  std::string stage;                     // "prepare"
  StageStatus status = StageStatus::kOk;
  std::string message;                   // one line
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<base::FileRecord> inputs, outputs;  // case-relative paths + SHA-256
  std::vector<std::string> warnings;
  double elapsed_s = 0.0;                // this stage's own time
  fs::path case_dir;                     // absolute
  fs::path report;                       // the report written; empty when none (cancelled,
                                         // or no valid case to write into)
  std::vector<std::string> summary;      // lines for a person (the CLI prints them)
  bool ok() const { return status == StageStatus::kOk || status == StageStatus::kWarning; }
};

// What a stage's body hands back; RunStage turns it into the StageResult and the report.
struct StageOutcome {
  bool ok = true;
  std::string message;
  nlohmann::json metrics = nlohmann::json::object();
  std::vector<std::string> inputs, outputs;  // case-relative; "camera:N" and PNGs are not hashed
  std::vector<std::string> warnings;
  std::vector<std::string> summary;
};

// The case as a stage sees it.
struct OpenedCase {
  fs::path dir;                // absolute, normalised
  io::CaseManifest manifest;
  std::vector<std::string> recovered;  // what RecoverInterruptedCommits did
};
// Makes the path absolute, finishes interrupted commits in the case (and a phantom's beside
// it), and loads case.json. Throws base::Error naming the file and the problem.
OpenedCase OpenCase(const fs::path& case_dir);

// A report's `command` is the stage; the effective options come from the options' Declare().
struct StageSpec {
  std::string name;                       // "prepare"
  nlohmann::json options;                 // effective options for the report
  std::vector<std::string> stale_inputs;  // case-relative inputs to warn about when stale
  bool needs_case = true;                 // false: the body makes the case (phantom)
  bool has_case = true;                   // false: no case at all (fem): no log, no case report
};

using StageBody = std::function<StageOutcome(const OpenedCase& c, const base::Progress& progress)>;

// Runs `body` as the stage `spec.name` on `case_dir` (see the header comment). Never throws
// for anything a user can cause: a failure is a StageResult with status kFailed.
StageResult RunStage(const StageSpec& spec, const fs::path& case_dir, const base::ProgressCallback& progress,
                     const base::CancellationToken& cancel, const StageBody& body);

// The current UTC time in strftime's `format` ("%Y-%m-%dT%H:%M:%SZ").
std::string UtcStamp(const char* format);

// The report of a finished stage, as written to CASE/reports/<stage>.json.
base::Report ToReport(const StageResult& r, const nlohmann::json& options);

}  // namespace resectar::pipeline
