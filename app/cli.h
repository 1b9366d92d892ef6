// Shared machinery of the `resectar` commands: console progress, logging to the console and
// to CASE/logs/, reports, options files, stale-input warnings and exit codes (DESIGN.md §3).
#pragma once

#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "core/base/log.h"
#include "core/base/progress.h"
#include "core/base/report.h"

namespace resectar::app {

namespace fs = std::filesystem;

enum ExitCode { kExitOk = 0, kExitFailed = 1, kExitUsage = 2 };

// Draws a progress bar on a terminal (stderr), plain "[ 40%] message" lines otherwise.
class ConsoleProgress {
 public:
  ConsoleProgress(bool enabled, bool is_terminal);
  void Update(double fraction, const std::string& message);
  void Finish();  // ends the bar's line

 private:
  bool enabled_;
  bool tty_;
  bool drawn_ = false;
  int last_percent_ = -1;
  std::string last_message_;
  std::chrono::steady_clock::time_point last_draw_{};
};

// Everything a command's Run function gets.
class CommandContext {
 public:
  CommandContext(std::string command, base::LogLevel console_level);
  ~CommandContext();

  const std::string& command() const { return command_; }
  // A Progress wired to the console bar (and cancellation on SIGINT).
  base::Progress progress();
  // Starts logging into CASE/logs/<command>-<UTC time>.log; returns the log path.
  fs::path AttachCaseLog(const fs::path& case_dir);
  double elapsed_s() const;
  // Logs a warning for each stale input (see base::FindStaleInputs).
  void WarnIfStale(const fs::path& case_dir, const std::vector<std::string>& inputs);
  // Fills version, elapsed time and the command (this one, unless report.command names the
  // stage, as when demo runs prepare) and writes CASE/reports/<command>.json.
  fs::path WriteReport(const fs::path& case_dir, base::Report report);
  // The same for a report at any path.
  void WriteReportFile(const fs::path& path, base::Report report);
  ConsoleProgress& console() { return console_; }

 private:
  std::string command_;
  std::chrono::steady_clock::time_point start_;
  ConsoleProgress console_;
  int console_sink_ = 0;
  int file_sink_ = 0;
  std::shared_ptr<std::ofstream> log_file_;
};

// One row of the command table.
struct Command {
  std::string name;
  std::string summary;
  // Adds the command's options to its subcommand; returns the function that runs it.
  std::function<std::function<int(CommandContext&)>(CLI::App* sub)> setup;
};

// Reads a flat JSON object of option values for `sub` and turns it into command-line words
// placed before the user's own arguments (so that the command line wins). Throws InputError
// naming the file and any key that is not an option of the command.
std::vector<std::string> OptionsFileArguments(const fs::path& file, const CLI::App& sub);

// The effective value of every option of `sub` (given, from a file, or default), for reports.
nlohmann::json EffectiveOptions(const CLI::App& sub);

// Runs a stage whose `body` fills and writes `report`. When the body throws a base::Error (not a
// cancellation), the report is written as "failed" with the error's message and the error is
// rethrown, so that every stage leaves a report saying why it stopped.
int RunWithFailureReport(const fs::path& case_dir, base::Report& report, CommandContext& context,
                         const std::function<int()>& body);

// A stage's result into `report` and on disk: logs the warnings, records the inputs and outputs
// with their hashes (PNG images and camera streams, "camera:N", are not recorded), the metrics,
// status and message; returns the report's path.
fs::path WriteStageReport(const fs::path& case_dir, base::Report& report, CommandContext& context, bool ok,
                          const std::string& message, const nlohmann::json& metrics,
                          const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
                          const std::vector<std::string>& warnings);

}  // namespace resectar::app
