#include "core/base/options.h"

namespace resectar::base {
namespace {
thread_local std::string g_last_failure;
}

namespace internal {
bool OptionCheckFailed(const char* expression, const char* /*file*/, int /*line*/) {
  g_last_failure = std::string("requires ") + expression;
  return false;
}
bool OptionCheckFailedWith(const std::string& reason) {
  g_last_failure = reason;
  return false;
}
}  // namespace internal

std::string LastOptionFailure() { return g_last_failure; }
void ClearOptionFailure() { g_last_failure.clear(); }

}  // namespace resectar::base
