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

// The condition that made the last Check() on this thread fail ("" if none).
std::string LastOptionFailure();

// Runs options.Check() and throws InputError("invalid <what> options: <condition>") on failure.
template <typename Options>
void CheckOptions(const Options& options, const std::string& what) {
  if (!options.Check()) {
    throw InputError("invalid " + what + " options: " + LastOptionFailure());
  }
}

}  // namespace resectar::base

#define RESECTAR_CHECK_OPTION(expr)                                               \
  do {                                                                            \
    if (!(expr)) {                                                                \
      return ::resectar::base::internal::OptionCheckFailed(#expr, __FILE__, __LINE__); \
    }                                                                             \
  } while (false)
