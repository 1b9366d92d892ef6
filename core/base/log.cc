#include "core/base/log.h"

#include <map>
#include <mutex>

namespace resectar::base {
namespace {
struct Registry {
  std::mutex mutex;
  std::map<int, std::pair<LogSink, LogLevel>> sinks;
  int next_id = 1;
};
Registry& GetRegistry() {
  static Registry* registry = new Registry();  // never destroyed: logging works during exit
  return *registry;
}
}  // namespace

const char* LogLevelName(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug: return "debug";
    case LogLevel::kInfo: return "info";
    case LogLevel::kWarning: return "warning";
    case LogLevel::kError: return "error";
  }
  return "?";
}

int AddLogSink(LogSink sink, LogLevel min_level) {
  auto& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  const int id = r.next_id++;
  r.sinks[id] = {std::move(sink), min_level};
  return id;
}

void RemoveLogSink(int id) {
  auto& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  r.sinks.erase(id);
}

void LogMessage(LogLevel level, const std::string& message) {
  auto& r = GetRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  for (auto& [id, entry] : r.sinks) {
    if (level >= entry.second) entry.first(level, message);
  }
}

}  // namespace resectar::base
