// Logging to any number of sinks (the console, CASE/logs/<command>.log, the GUI's log view).
// Thread-safe. Usage: LogInfo() << "read " << n << " points";
#pragma once

#include <functional>
#include <sstream>
#include <string>

namespace resectar::base {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

const char* LogLevelName(LogLevel level);

using LogSink = std::function<void(LogLevel level, const std::string& message)>;

// Adds a sink that receives messages at or above min_level; returns an id for RemoveLogSink.
int AddLogSink(LogSink sink, LogLevel min_level);
void RemoveLogSink(int id);

void LogMessage(LogLevel level, const std::string& message);

// Collects a message and logs it when destroyed (at the end of the full expression).
class LogLine {
 public:
  explicit LogLine(LogLevel level) : level_(level) {}
  ~LogLine() { LogMessage(level_, stream_.str()); }
  template <typename T>
  LogLine& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};

inline LogLine LogDebug() { return LogLine(LogLevel::kDebug); }
inline LogLine LogInfo() { return LogLine(LogLevel::kInfo); }
inline LogLine LogWarning() { return LogLine(LogLevel::kWarning); }
inline LogLine LogError() { return LogLine(LogLevel::kError); }

}  // namespace resectar::base
