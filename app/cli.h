// Shared machinery of the `resectar` commands: console progress, console logging, Ctrl-C as
// cancellation, and printing a stage's result with its exit code (DESIGN.md §3). The stages
// themselves (reports, logs in CASE/logs/, stale-input warnings) live in core/pipeline.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <string>

#include "core/base/log.h"
#include "core/base/option_set.h"
#include "core/base/progress.h"
#include "core/pipeline/stage.h"

namespace resectar::app {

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

// Everything a command's runner gets.
class CommandContext {
 public:
  CommandContext(std::string command, base::LogLevel console_level);
  ~CommandContext();

  const std::string& command() const { return command_; }
  // The console bar as a stage's progress callback.
  base::ProgressCallback progress();
  // Set by Ctrl-C.
  const base::CancellationToken& cancel() const;
  ConsoleProgress& console() { return console_; }
  // Prints a stage's result — its summary and report on success, the reason on failure — and
  // returns the exit code.
  int Finish(const pipeline::StageResult& result);

 private:
  std::string command_;
  ConsoleProgress console_;
  int console_sink_ = 0;
};

// One row of the command table.
struct Command {
  std::string name;
  std::string summary;
  // Declares the command's options into `set` (bound to state the runner owns) and returns the
  // function that runs it.
  std::function<std::function<int(CommandContext&)>(base::OptionSet& set)> setup;
};

// A command whose options are all `Options` (declared by Options::Declare):
// `run(options, context)` returns the exit code.
template <typename Options, typename Run>
Command OptionsCommand(std::string name, std::string summary, Run run) {
  Command c;
  c.name = std::move(name);
  c.summary = std::move(summary);
  c.setup = [run](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    auto options = std::make_shared<Options>();
    options->Declare(set);
    return [options, run](CommandContext& context) { return run(*options, context); };
  };
  return c;
}

// A command that runs one stage on --case DIR with options `Options` (declared by
// Options::Declare): `run(case, options, progress, cancel)`.
template <typename Options, typename Run>
Command CaseCommand(std::string name, std::string summary, std::string case_help, Run run) {
  Command c;
  c.name = std::move(name);
  c.summary = std::move(summary);
  c.setup = [case_help, run](base::OptionSet& set) -> std::function<int(CommandContext&)> {
    struct State {
      std::string case_dir;
      Options options;
    };
    auto state = std::make_shared<State>();
    set.Path("case", state->case_dir, case_help.c_str(), true);
    state->options.Declare(set);
    return [state, run](CommandContext& context) {
      return context.Finish(run(state->case_dir, state->options, context.progress(), context.cancel()));
    };
  };
  return c;
}

}  // namespace resectar::app
