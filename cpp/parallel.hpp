// Threads for the dense kernels (the supernodal Cholesky's large fronts): std::thread, no
// OpenMP (wheels loaded in the same process, pycolmap's and pytheia's, bundle their own
// libgomp; a second runtime and its fork() hazards are avoided). Threads are started per
// call and joined before it returns, so nothing outlives a call (no pool to break on fork).
#pragma once
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "interrupt.hpp"

#ifdef __linux__
#include <sched.h>
#endif

namespace shonan {

// Threads the kernels may use: SHONAN_GTSAM_THREADS if set (an integer >= 1, else
// std::invalid_argument), otherwise the CPUs this process may run on (its affinity mask on
// Linux, else std::thread::hardware_concurrency()), at least 1.
inline int thread_count() {
  if (const char* text = std::getenv("SHONAN_GTSAM_THREADS")) {
    char* end = nullptr;
    errno = 0;
    const long value = std::strtol(text, &end, 10);
    if (end == text || *end != '\0' || errno || value < 1 || value > 1 << 20)
      throw std::invalid_argument("SHONAN_GTSAM_THREADS must be an integer >= 1, got '" +
                                  std::string(text) + "'");
    return static_cast<int>(value);
  }
#ifdef __linux__
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0 && CPU_COUNT(&set) > 0) return CPU_COUNT(&set);
#endif
  return std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

// Calls fn(i) once for each i in [0, count) on up to `threads` threads (the calling thread
// among them), each thread taking the next index from a shared counter. Which thread runs an
// index never changes what fn(i) computes, so results are those of the sequential loop as
// long as the fn(i) write disjoint data. The first exception thrown by any fn(i) stops the
// remaining indices and is rethrown here after every thread has joined; a thread that cannot
// be started leaves its share to the others. The calling thread polls its interrupt hook
// (cpp/interrupt.hpp) after each of its tasks: a stop ends the loop like an exception.
template <typename Fn>
void parallel_for(int count, int threads, const Fn& fn) {
  std::atomic<int> next{0};
  std::atomic<bool> stop{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&]() noexcept {
    while (!stop.load(std::memory_order_relaxed)) {
      const int i = next.fetch_add(1);
      if (i >= count) break;
      try {
        fn(i);
        interrupt::poll();  // the calling thread's hook, if any (workers have none)
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        stop = true;
      }
    }
  };
  std::vector<std::thread> workers;
  const int extra = std::min(threads, count) - 1;
  if (extra > 0) {
    try {
      workers.reserve(static_cast<std::size_t>(extra));
      for (int t = 0; t < extra; ++t) workers.emplace_back(work);
    } catch (...) {  // std::system_error or std::bad_alloc: fewer threads
    }
  }
  work();
  for (std::thread& worker : workers) worker.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace shonan
