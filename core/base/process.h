// Running external programs (colmap, tetgen) as DESIGN.md §2 asks: from an argument vector,
// never through a shell; with a timeout; stdout and stderr captured (merged, line by line, for
// the log and for progress parsing); a missing program named together with the Debian package
// that provides it.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/base/progress.h"

namespace resectar::base {

struct ProcessOptions {
  std::vector<std::string> argv;      // argv[0] is looked up on PATH unless it has a '/'
  std::string debian_package;         // named in the error when argv[0] is missing
  double timeout_s = 3600.0;          // wall-clock limit [s]; <= 0: none
  std::filesystem::path working_dir;  // empty: the current folder
  // Called for every complete output line (stdout and stderr merged), from the calling thread.
  std::function<void(const std::string& line)> on_line;
  CancellationToken cancel;  // kills the program when set
  // Variables set in the program's environment on top of ours (NAME, value); `keep_existing`
  // leaves a variable the user already set alone.
  std::vector<std::pair<std::string, std::string>> environment;
  bool keep_existing = true;
  bool Check() const;
};

struct ProcessResult {
  int exit_code = -1;       // the program's exit status; -1 if killed by a signal
  int signal = 0;           // the signal that ended it, 0 if none
  bool timed_out = false;   // killed because timeout_s passed
  bool cancelled = false;   // killed because the token was set
  double elapsed_s = 0.0;
  std::string output;       // everything it printed (capped at 16 MiB, the tail is kept)
  bool ok() const { return exit_code == 0 && !timed_out && !cancelled; }
};

// Full path of `program` on PATH, or empty.
std::string FindProgram(const std::string& program);

// Runs the program and waits. Throws ExternalProgramError when it cannot be started (the
// message names the program and the Debian package); a non-zero exit, timeout or cancellation
// is reported in the result, not thrown.
ProcessResult RunProcess(const ProcessOptions& options);

}  // namespace resectar::base
