// Options convention (DESIGN.md §2): options are structs with in-class defaults, a one-line
// comment with the unit, and `bool Check() const` written with RESECTAR_CHECK_OPTION, which
// records the failed condition so that the command boundary can report which one failed.
#pragma once

#include <string>

#include "core/base/error.h"

namespace resectar::base {
namespace internal {
// Records the failed condition; returns false so that Check() can `return` it.
bool OptionCheckFailed(const char* expression, const char* file, int line);
}  // namespace internal

// The condition that made the last Check() on this thread fail ("" if none). Cleared by
// ClearOptionFailure(), which CheckOptions and base::CheckOptionSet call before each Check(), so
// a reason never comes from an earlier check.
std::string LastOptionFailure();
void ClearOptionFailure();

namespace internal {
// Records `reason` as written ("--frames: must be ≥ 1"); returns false.
bool OptionCheckFailedWith(const std::string& reason);
}  // namespace internal

// Runs options.Check() and throws InputError("invalid <what> options: <condition>") on failure.
template <typename Options>
void CheckOptions(const Options& options, const std::string& what) {
  ClearOptionFailure();
  if (!options.Check()) {
    const std::string reason = LastOptionFailure();
    throw InputError("invalid " + what + " options: " +
                     (reason.empty() ? "the combination of values is not allowed" : reason));
  }
}

}  // namespace resectar::base

#define RESECTAR_CHECK_OPTION(expr)                                               \
  do {                                                                            \
    if (!(expr)) {                                                                \
      return ::resectar::base::internal::OptionCheckFailed(#expr, __FILE__, __LINE__); \
    }                                                                             \
  } while (false)

// A check whose failure names the flag(s) and the reason, for relations between fields:
// RESECTAR_CHECK_OPTION_MSG(max > min, "--max-depth must exceed --min-depth").
#define RESECTAR_CHECK_OPTION_MSG(expr, reason)                                      \
  do {                                                                              \
    if (!(expr)) {                                                                  \
      return ::resectar::base::internal::OptionCheckFailedWith(reason);             \
    }                                                                               \
  } while (false)
