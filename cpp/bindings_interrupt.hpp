// The Python side of cpp/interrupt.hpp: a hook whose check runs Python's signal handlers
// (Ctrl-C) and whose deadline is a time.perf_counter() value, and the translation of a stop
// into Python: Interrupted re-raises the pending exception (KeyboardInterrupt), and
// DeadlineExceeded raises _core.DeadlineExceeded (a TimeoutError).
#pragma once
#include <nanobind/nanobind.h>

#include <cmath>
#include <limits>
#include <stdexcept>

#include "interrupt.hpp"

namespace shonan::interrupt {

// Seconds from now to `deadline`, a time.perf_counter() value (inf: none). GIL held.
inline double seconds_until(double deadline) {
  if (std::isnan(deadline)) throw std::invalid_argument("deadline must be a time.perf_counter() value or inf, got nan");
  if (deadline == std::numeric_limits<double>::infinity()) return deadline;
  if (deadline == -std::numeric_limits<double>::infinity()) return 0.0;
  const double now = nanobind::cast<double>(nanobind::module_::import_("time").attr("perf_counter")());
  return deadline - now;
}

// Runs Python's signal handlers (they run on the main thread only; elsewhere nothing), the
// GIL reacquired for the call: true when one raised (the exception stays pending).
inline bool python_signals(void*) {
  nanobind::gil_scoped_acquire acquire;
  return PyErr_CheckSignals() != 0;
}

// Construct with the GIL held, before releasing it around the kernel.
struct PythonHook : Hook {
  explicit PythonHook(double deadline = std::numeric_limits<double>::infinity())
      : Hook(&python_signals, nullptr, seconds_until(deadline)) {}
};

// Once per module: _core.DeadlineExceeded and the translation of Interrupted.
inline void bind_exceptions(nanobind::module_& m) {
  static bool done = false;
  if (done) return;
  done = true;
  nanobind::exception<DeadlineExceeded>(m, "DeadlineExceeded", PyExc_TimeoutError);
  nanobind::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const Interrupted&) {
      if (!PyErr_Occurred()) PyErr_SetNone(PyExc_KeyboardInterrupt);  // normally already pending
    }
  });
}

}  // namespace shonan::interrupt
