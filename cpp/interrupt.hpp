// Cooperative cancellation of the long C++ kernels (the supernodal Cholesky's analysis and
// factorization, the level solver's assembly): Ctrl-C and time limits act within
// milliseconds even inside them.
//
// A binding that runs a kernel without the GIL installs a Hook on its thread for the call
// (RAII): a check (the binding's: reacquire the GIL briefly, run Python's signal handlers
// with PyErr_CheckSignals) and a deadline. The kernels call poll(work) between units of work
// (every front, every tile of a parallel front, every few thousand edges or columns) with
// the multiply-adds done since the last call; poll() reads the clock once about every
// kClockWork multiply-adds and runs the check at most every kCheckInterval, so polling costs
// nothing measurable. A stop throws Interrupted (a Python exception is pending: the binding
// re-raises it, KeyboardInterrupt for Ctrl-C) or DeadlineExceeded; nothing computed changes
// when no stop is asked (polling reads no data of the kernels).
//
// The hook is thread-local: the worker threads of parallel_for (cpp/parallel.hpp) never poll
// (they stop taking tasks once the calling thread's poll throws), and a kernel called with no
// hook installed (C++ tests, other bindings) polls for nothing.
#pragma once
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>

namespace shonan::interrupt {

// The hook's check asked to stop (a Python exception, e.g. KeyboardInterrupt, is pending).
struct Interrupted : std::exception {
  const char* what() const noexcept override { return "interrupted"; }
};

// The hook's deadline passed.
struct DeadlineExceeded : std::exception {
  const char* what() const noexcept override { return "the deadline passed inside the computation"; }
};

// Multiply-adds between two clock reads (about 20 us of work), and the least time between
// two checks (each may take the GIL).
constexpr double kClockWork = 1 << 16;
constexpr std::chrono::milliseconds kCheckInterval{10};

class Hook;
inline thread_local Hook* current_hook = nullptr;

class Hook {
 public:
  using Clock = std::chrono::steady_clock;
  using Check = bool (*)(void*);  // true: stop (Interrupted)

  // Installed on this thread until destroyed; `seconds_left` (inf: none) from now on throws
  // DeadlineExceeded at the next poll; a null check only watches the deadline.
  Hook(Check check, void* context, double seconds_left)
      : check_(check), context_(context), previous_(current_hook) {
    const Clock::time_point now = Clock::now();
    next_check_ = now + kCheckInterval;
    has_deadline_ = std::isfinite(seconds_left);
    if (has_deadline_) {
      const double s = std::max(seconds_left, 0.0);
      deadline_ = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(std::min(s, 1e9)));
      if (deadline_ < next_check_) next_check_ = deadline_;
    }
    current_hook = this;
  }
  ~Hook() { current_hook = previous_; }
  Hook(const Hook&) = delete;
  Hook& operator=(const Hook&) = delete;

  void poll(double work) {
    work_ += work;
    if (work_ < kClockWork) return;
    work_ = 0.0;
    const Clock::time_point now = Clock::now();
    if (now < next_check_) return;
    next_check_ = now + kCheckInterval;
    if (has_deadline_) {
      if (now >= deadline_) throw DeadlineExceeded();
      if (deadline_ < next_check_) next_check_ = deadline_;
    }
    if (check_ && check_(context_)) throw Interrupted();
  }

 private:
  Check check_;
  void* context_;
  Hook* previous_;
  double work_ = 0.0;
  bool has_deadline_ = false;
  Clock::time_point next_check_, deadline_;
};

// Called by the kernels with the multiply-adds (or a comparable count of operations) done
// since their last call; kClockWork forces a clock read. No-op without a hook on this thread.
inline void poll(double work = kClockWork) {
  if (Hook* hook = current_hook) hook->poll(work);
}

}  // namespace shonan::interrupt
