#include "core/pipeline/stage.h"

#include <chrono>
#include <ctime>
#include <fstream>
#include <memory>

#include "core/base/error.h"
#include "core/base/log.h"
#include "core/base/staged_dir.h"

namespace resectar::pipeline {

std::string UtcStamp(const char* format) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buffer[64];
  std::strftime(buffer, sizeof(buffer), format, &tm);
  return buffer;
}

namespace {

// CASE/logs/<stage>-<UTC>.log for the stage's duration (every level).
class CaseLog {
 public:
  CaseLog(const fs::path& case_dir, const std::string& stage) {
    const fs::path dir = case_dir / "logs";
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw base::IoError(dir.string(), "cannot create the log folder: " + ec.message());
    path_ = dir / (stage + "-" + UtcStamp("%Y%m%dT%H%M%SZ") + ".log");
    auto file = std::make_shared<std::ofstream>(path_, std::ios::app);
    if (!*file) throw base::IoError(path_.string(), "cannot write the log");
    sink_ = base::AddLogSink(
        [file](base::LogLevel level, const std::string& message) {
          *file << UtcStamp("%Y-%m-%dT%H:%M:%SZ") << ' ' << base::LogLevelName(level) << ' ' << message << '\n';
          file->flush();
        },
        base::LogLevel::kDebug);
  }
  ~CaseLog() { base::RemoveLogSink(sink_); }
  CaseLog(const CaseLog&) = delete;
  CaseLog& operator=(const CaseLog&) = delete;

 private:
  fs::path path_;
  int sink_ = 0;
};

// The first line of an exception's text (OpenCV's run over several).
std::string FirstLine(const std::string& text) {
  const auto nl = text.find('\n');
  std::string line = nl == std::string::npos ? text : text.substr(0, nl);
  while (!line.empty() && (line.back() == ' ' || line.back() == '\r')) line.pop_back();
  return line.empty() ? text : line;
}

void Record(const fs::path& case_dir, const std::vector<std::string>& paths, bool outputs,
            std::vector<base::FileRecord>* records) {
  for (const auto& p : paths) {
    if (p.rfind("camera:", 0) == 0) continue;
    if (outputs && fs::path(p).extension() == ".png") continue;  // images are many and checked by eye
    const fs::path abs = fs::path(p).is_absolute() ? fs::path(p) : case_dir / p;
    std::error_code ec;
    if (!fs::is_regular_file(abs, ec)) continue;
    records->push_back(base::RecordFile(case_dir, abs));
  }
}

}  // namespace

const char* ToString(StageStatus s) {
  switch (s) {
    case StageStatus::kWarning: return "warning";
    case StageStatus::kFailed: return "failed";
    case StageStatus::kCancelled: return "cancelled";
    default: return "ok";
  }
}

OpenedCase OpenCase(const fs::path& case_dir) {
  if (case_dir.empty()) throw base::InputError("no case folder given (--case DIR)");
  OpenedCase c;
  c.dir = fs::absolute(case_dir).lexically_normal();
  if (c.dir.filename().empty()) c.dir = c.dir.parent_path();
  std::error_code ec;
  if (!fs::is_directory(c.dir, ec)) {
    throw base::IoError(c.dir.string(), fs::exists(c.dir, ec) ? "is not a folder" : "no such case folder");
  }
  c.recovered = base::RecoverInterruptedCommits(c.dir);
  // A commit of the case folder itself (phantom --out) is journalled beside it.
  for (auto& line : base::RecoverInterruptedCommits(c.dir.parent_path(), c.dir.filename().string())) {
    c.recovered.push_back(std::move(line));
  }
  c.manifest = io::LoadCase(c.dir);
  return c;
}

base::Report ToReport(const StageResult& r, const nlohmann::json& options) {
  base::Report report;
  report.command = r.stage;
  report.status = r.status == StageStatus::kFailed ? "failed" : r.status == StageStatus::kWarning ? "warning" : "ok";
  report.message = r.message;
  report.elapsed_s = r.elapsed_s;
  report.version = base::Version();
  report.options = options;
  report.inputs = r.inputs;
  report.outputs = r.outputs;
  report.metrics = r.metrics;
  report.warnings = r.warnings;
  return report;
}

StageResult RunStage(const StageSpec& spec, const fs::path& case_dir, const base::ProgressCallback& progress,
                     const base::CancellationToken& cancel, const StageBody& body) {
  const auto start = std::chrono::steady_clock::now();
  StageResult result;
  result.stage = spec.name;
  const base::Progress p(progress ? progress : base::ProgressCallback([](double, const std::string&) {}), cancel);
  std::unique_ptr<CaseLog> log;
  bool can_report = false;
  auto fail = [&](const std::string& message) {
    result.status = StageStatus::kFailed;
    result.message = message;
  };
  try {
    OpenedCase c;
    if (!spec.has_case) {
      c.dir = fs::current_path();
    } else if (spec.needs_case) {
      c = OpenCase(case_dir);
    } else {
      c.dir = fs::absolute(case_dir).lexically_normal();
      if (c.dir.filename().empty()) c.dir = c.dir.parent_path();
    }
    result.case_dir = c.dir;
    if (spec.has_case && spec.needs_case) {
      log = std::make_unique<CaseLog>(c.dir, spec.name);
      can_report = true;
      for (const auto& line : c.recovered) base::LogWarning() << line;
      for (const auto& w : base::FindStaleInputs(c.dir, spec.stale_inputs)) result.warnings.push_back(w);
    }
    StageOutcome out = body(c, p);
    if (!spec.needs_case && spec.has_case) {  // the body made the case
      log = std::make_unique<CaseLog>(c.dir, spec.name);
      can_report = true;
    }
    result.message = out.message;
    result.metrics = out.metrics;
    result.summary = out.summary;
    result.warnings.insert(result.warnings.end(), out.warnings.begin(), out.warnings.end());
    Record(c.dir, out.inputs, false, &result.inputs);
    Record(c.dir, out.outputs, true, &result.outputs);
    result.status = !out.ok ? StageStatus::kFailed
                    : result.warnings.empty() ? StageStatus::kOk
                                              : StageStatus::kWarning;
  } catch (const base::CancelledError&) {
    result.status = StageStatus::kCancelled;
    result.message = spec.name + " cancelled; earlier results are unchanged";
  } catch (const base::Error& e) {
    fail(e.what());
  } catch (const std::bad_alloc&) {
    fail("out of memory");
  } catch (const nlohmann::json::exception& e) {
    fail(std::string("malformed JSON: ") + e.what());
  } catch (const std::exception& e) {
    fail("internal error: " + FirstLine(e.what()));
  }
  for (const auto& w : result.warnings) base::LogWarning() << w;
  // The caller shows the failure; the case log keeps it too.
  if (result.status == StageStatus::kFailed) base::LogDebug() << spec.name << " failed: " << result.message;
  result.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (can_report && result.status != StageStatus::kCancelled) {
    try {
      const base::Report report = ToReport(result, spec.options);
      result.report = base::WriteReport(result.case_dir, report);
    } catch (const base::Error& e) {
      base::LogError() << "the report could not be written: " << e.what();
      if (result.ok()) fail(std::string("the report could not be written: ") + e.what());
    }
  }
  return result;
}

}  // namespace resectar::pipeline
