// Progress reporting and cancellation for long work (DESIGN.md §2, "Long work runs as a
// controller"). A controller takes a Progress and calls Report(fraction, message) and
// ThrowIfCancelled() at safe points; the CLI draws a bar, the GUI a widget.
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <string>

namespace resectar::base {

// Shared, thread-safe cancellation flag. Copies refer to the same flag.
class CancellationToken {
 public:
  CancellationToken() : flag_(std::make_shared<std::atomic<bool>>(false)) {}
  void Cancel() { flag_->store(true); }
  bool IsCancelled() const { return flag_->load(); }

 private:
  std::shared_ptr<std::atomic<bool>> flag_;
};

// fraction in [0, 1]; message is a short human description of the current step.
using ProgressCallback = std::function<void(double fraction, const std::string& message)>;

// A view on a callback covering the sub-range [begin, end] of the parent's [0, 1]; nested
// stages each see their own [0, 1]. Fractions are clamped and never go backwards.
class Progress {
 public:
  Progress() = default;
  explicit Progress(ProgressCallback callback, CancellationToken token = CancellationToken())
      : callback_(std::move(callback)), token_(std::move(token)) {}

  // A child that maps its [0, 1] to [begin, end] of this one.
  Progress Sub(double begin, double end) const;

  void Report(double fraction, const std::string& message) const;
  bool IsCancelled() const { return token_.IsCancelled(); }
  // Throws CancelledError when cancellation was requested.
  void ThrowIfCancelled() const;
  const CancellationToken& token() const { return token_; }

 private:
  ProgressCallback callback_;
  CancellationToken token_;
  double begin_ = 0.0;
  double end_ = 1.0;
};

}  // namespace resectar::base
