#include "app/cli.h"

#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>

#include "core/base/error.h"
#include "core/base/file_util.h"

namespace resectar::app {

namespace {
base::CancellationToken& InterruptToken() {
  static base::CancellationToken token;
  return token;
}
extern "C" void OnInterrupt(int) { InterruptToken().Cancel(); }

std::string UtcStamp(const char* format) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buffer[64];
  std::strftime(buffer, sizeof(buffer), format, &tm);
  return buffer;
}
}  // namespace

ConsoleProgress::ConsoleProgress(bool enabled, bool is_terminal)
    : enabled_(enabled), tty_(is_terminal) {}

void ConsoleProgress::Update(double fraction, const std::string& message) {
  if (!enabled_) return;
  const int percent = static_cast<int>(fraction * 100.0 + 0.5);
  if (tty_) {
    const auto now = std::chrono::steady_clock::now();
    if (percent == last_percent_ && message == last_message_ &&
        now - last_draw_ < std::chrono::milliseconds(100)) {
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
      start_(std::chrono::steady_clock::now()),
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
  if (file_sink_) base::RemoveLogSink(file_sink_);
}

base::Progress CommandContext::progress() {
  return base::Progress(
      [this](double fraction, const std::string& message) { console_.Update(fraction, message); },
      InterruptToken());
}

fs::path CommandContext::AttachCaseLog(const fs::path& case_dir) {
  const fs::path dir = case_dir / "logs";
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw base::IoError(dir.string(), "cannot create the log folder: " + ec.message());
  const fs::path path = dir / (command_ + "-" + UtcStamp("%Y%m%dT%H%M%SZ") + ".log");
  log_file_ = std::make_shared<std::ofstream>(path, std::ios::app);
  if (!*log_file_) throw base::IoError(path.string(), "cannot write the log");
  auto file = log_file_;
  file_sink_ = base::AddLogSink(
      [file](base::LogLevel level, const std::string& message) {
        *file << UtcStamp("%Y-%m-%dT%H:%M:%SZ") << ' ' << base::LogLevelName(level) << ' '
              << message << '\n';
        file->flush();
      },
      base::LogLevel::kDebug);
  return path;
}

double CommandContext::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void CommandContext::WarnIfStale(const fs::path& case_dir, const std::vector<std::string>& inputs) {
  for (const auto& w : base::FindStaleInputs(case_dir, inputs)) base::LogWarning() << w;
}

fs::path CommandContext::WriteReport(const fs::path& case_dir, base::Report report) {
  if (report.command.empty()) report.command = command_;
  const fs::path path = case_dir / "reports" / (report.command + ".json");
  WriteReportFile(path, std::move(report));
  return path;
}

void CommandContext::WriteReportFile(const fs::path& path, base::Report report) {
  if (report.command.empty()) report.command = command_;
  report.version = base::Version();
  report.elapsed_s = elapsed_s();
  base::WriteReportFile(path, report);
}

std::vector<std::string> OptionsFileArguments(const fs::path& file, const CLI::App& sub) {
  const std::string text = base::ReadFileBytes(file, 16u << 20);
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) throw base::FormatError(file.string(), "not valid JSON");
  if (!j.is_object()) {
    throw base::FormatError(file.string(), "an options file holds one JSON object {\"name\": value}");
  }
  std::vector<std::string> words;
  for (const auto& [key, value] : j.items()) {
    const CLI::Option* opt = sub.get_option_no_throw("--" + key);
    if (!opt || key == "options" || key == "help") {
      throw base::FormatError(file.string(), "'" + key + "' is not an option of `" +
                                                 sub.get_name() + "` (see resectar " +
                                                 sub.get_name() + " --help)");
    }
    auto scalar = [&](const nlohmann::json& v) -> std::string {
      if (v.is_string()) return v.get<std::string>();
      if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
      if (v.is_number()) return v.dump();
      throw base::FormatError(file.string(), "must be a string, number or boolean",
                              "option '" + key + "'");
    };
    if (opt->get_items_expected_min() == 0) {  // a flag
      words.push_back("--" + key + "=" + scalar(value));
    } else if (value.is_array()) {
      words.push_back("--" + key);
      for (const auto& v : value) words.push_back(scalar(v));
    } else {
      words.push_back("--" + key);
      words.push_back(scalar(value));
    }
  }
  return words;
}

nlohmann::json EffectiveOptions(const CLI::App& sub) {
  nlohmann::json j = nlohmann::json::object();
  for (const CLI::Option* opt : sub.get_options()) {
    const auto& long_names = opt->get_lnames();
    std::string name = !long_names.empty() ? long_names.front() : opt->get_name();
    if (name == "help" || name == "options" || name.empty()) continue;
    if (opt->count() > 0) {
      const auto& r = opt->results();
      if (opt->get_items_expected_min() == 0) {
        j[name] = opt->as<bool>();
      } else if (r.size() == 1) {
        j[name] = r.front();
      } else {
        j[name] = r;
      }
    } else if (opt->get_items_expected_min() == 0) {
      j[name] = false;
    } else {
      j[name] = opt->get_default_str();
    }
  }
  return j;
}

int RunWithFailureReport(const fs::path& case_dir, base::Report& report, CommandContext& context,
                         const std::function<int()>& body) {
  try {
    return body();
  } catch (const base::CancelledError&) {
    throw;
  } catch (const base::Error& e) {
    report.status = "failed";
    report.message = e.what();
    context.WriteReport(case_dir, report);
    throw;
  }
}

fs::path WriteStageReport(const fs::path& case_dir, base::Report& report, CommandContext& context, bool ok,
                          const std::string& message, const nlohmann::json& metrics,
                          const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
                          const std::vector<std::string>& warnings) {
  context.console().Finish();
  for (const auto& w : warnings) base::LogWarning() << w;
  for (const auto& in : inputs) {
    if (in.rfind("camera:", 0) != 0) report.inputs.push_back(base::RecordFile(case_dir, in));
  }
  for (const auto& out : outputs) {
    if (out.find(".png") == std::string::npos) report.outputs.push_back(base::RecordFile(case_dir, out));
  }
  report.metrics = metrics;
  report.status = ok ? "ok" : "failed";
  report.message = message;
  return context.WriteReport(case_dir, report);
}

}  // namespace resectar::app
