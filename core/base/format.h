// Numbers as the project's tables and messages write them.
#pragma once

#include <cmath>
#include <cstdio>
#include <string>

namespace resectar::base {

// Fixed-point with `digits` decimals; empty for a non-finite value (a missing cell in a CSV
// table, as the stereo commands' track.csv files leave it).
inline std::string FixedOrEmpty(double v, int digits) {
  if (!std::isfinite(v)) return "";
  char b[48];
  std::snprintf(b, sizeof(b), "%.*f", digits, v);
  return b;
}

}  // namespace resectar::base
