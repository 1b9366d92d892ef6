// The IEEE default floating-point mode for a scope: round to nearest, no flush-to-zero, no
// denormals-are-zero. Threads inherit the mode of the thread that creates them, and a library
// loaded into the GUI (GL drivers, plugins) may have changed it on the GUI thread; numerical
// work that must give the GUI and the command line the same result starts with this guard
// before it creates its worker threads. The caller's mode is restored on exit.
#pragma once

#include <cfenv>

#if defined(__SSE__) || defined(__x86_64__)
#include <xmmintrin.h>
#define RESECTAR_HAVE_MXCSR 1
#endif

namespace resectar::base {

class DefaultFloatingPointMode {
 public:
  DefaultFloatingPointMode() {
    std::fegetenv(&saved_env_);
    std::fesetround(FE_TONEAREST);
#ifdef RESECTAR_HAVE_MXCSR
    saved_csr_ = _mm_getcsr();
    // Exceptions masked, round to nearest, FTZ (bit 15) and DAZ (bit 6) off: 0x1F80.
    _mm_setcsr(0x1F80u | (saved_csr_ & 0x3Fu));
#endif
  }
  ~DefaultFloatingPointMode() {
#ifdef RESECTAR_HAVE_MXCSR
    _mm_setcsr(saved_csr_);
#endif
    std::fesetenv(&saved_env_);
  }
  DefaultFloatingPointMode(const DefaultFloatingPointMode&) = delete;
  DefaultFloatingPointMode& operator=(const DefaultFloatingPointMode&) = delete;

 private:
  std::fenv_t saved_env_;
#ifdef RESECTAR_HAVE_MXCSR
  unsigned saved_csr_ = 0;
#endif
};

}  // namespace resectar::base
