#include "app/cli.h"

#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <iostream>

namespace resectar::app {

namespace {
base::CancellationToken& InterruptToken() {
  static base::CancellationToken token;
  return token;
}
extern "C" void OnInterrupt(int) { InterruptToken().Cancel(); }
}  // namespace

ConsoleProgress::ConsoleProgress(bool enabled, bool is_terminal) : enabled_(enabled), tty_(is_terminal) {}

void ConsoleProgress::Update(double fraction, const std::string& message) {
  if (!enabled_) return;
  const int percent = static_cast<int>(fraction * 100.0 + 0.5);
  if (tty_) {
    const auto now = std::chrono::steady_clock::now();
    if (percent == last_percent_ && message == last_message_ && now - last_draw_ < std::chrono::milliseconds(100)) {
      return;
    }
    last_draw_ = now;
    constexpr int kWidth = 30;
    const int filled = percent * kWidth / 100;
    std::string bar(filled, '#');
    bar.resize(kWidth, '.');
    std::fprintf(stderr, "\r[%s] %3d%% %-50.50s", bar.c_str(), percent, message.c_str());
    std::fflush(stderr);
    drawn_ = true;
  } else if (message != last_message_ || percent / 10 != last_percent_ / 10) {
    std::fprintf(stderr, "[%3d%%] %s\n", percent, message.c_str());
  }
  last_percent_ = percent;
  last_message_ = message;
}

void ConsoleProgress::Finish() {
  if (drawn_) std::fprintf(stderr, "\n");
  drawn_ = false;
}

CommandContext::CommandContext(std::string command, base::LogLevel console_level)
    : command_(std::move(command)),
      console_(console_level <= base::LogLevel::kInfo, ::isatty(STDERR_FILENO) != 0) {
  console_sink_ = base::AddLogSink(
      [this](base::LogLevel level, const std::string& message) {
        console_.Finish();
        if (level >= base::LogLevel::kWarning) {
          std::cerr << base::LogLevelName(level) << ": " << message << std::endl;
        } else {
          std::cerr << message << std::endl;
        }
      },
      console_level);
  std::signal(SIGINT, OnInterrupt);
}

CommandContext::~CommandContext() {
  console_.Finish();
  base::RemoveLogSink(console_sink_);
}

base::ProgressCallback CommandContext::progress() {
  return [this](double fraction, const std::string& message) { console_.Update(fraction, message); };
}

const base::CancellationToken& CommandContext::cancel() const { return InterruptToken(); }

int CommandContext::Finish(const pipeline::StageResult& r) {
  console_.Finish();
  const std::string report = r.report.empty() ? "" : " (report " + r.report.string() + ")";
  if (r.status == pipeline::StageStatus::kCancelled) {
    std::cerr << "resectar " << command_ << ": cancelled; earlier results are unchanged" << std::endl;
    return kExitFailed;
  }
  if (!r.ok()) {
    std::cerr << "resectar " << command_ << ": " << (r.message.empty() ? "failed" : r.message) << report << std::endl;
    return kExitFailed;
  }
  std::cout << command_ << ": " << r.message << "\n";
  for (const auto& text : r.summary) {
    std::size_t start = 0;
    while (start <= text.size()) {  // every line of a multi-line summary indented
      const std::size_t end = text.find('\n', start);
      const std::string line = text.substr(start, end == std::string::npos ? std::string::npos : end - start);
      if (!line.empty()) std::cout << "  " << line << "\n";
      if (end == std::string::npos) break;
      start = end + 1;
    }
  }
  if (!r.report.empty()) std::cout << "  report " << r.report.string() << "\n";
  std::cout << std::flush;
  return kExitOk;
}

}  // namespace resectar::app
