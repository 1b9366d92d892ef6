#include "core/base/progress.h"

#include <algorithm>

#include "core/base/error.h"

namespace resectar::base {

Progress Progress::Sub(double begin, double end) const {
  Progress child = *this;
  begin = std::clamp(begin, 0.0, 1.0);
  end = std::clamp(end, begin, 1.0);
  child.begin_ = begin_ + (end_ - begin_) * begin;
  child.end_ = begin_ + (end_ - begin_) * end;
  return child;
}

void Progress::Report(double fraction, const std::string& message) const {
  if (!callback_) return;
  if (!(fraction >= 0.0)) fraction = 0.0;  // also catches NaN
  fraction = std::min(fraction, 1.0);
  callback_(begin_ + (end_ - begin_) * fraction, message);
}

void Progress::ThrowIfCancelled() const {
  if (token_.IsCancelled()) throw CancelledError();
}

}  // namespace resectar::base
