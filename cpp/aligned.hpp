// Buffers that Eigen maps and reduces over. Eigen's vectorized reductions over a Map peel
// the elements before the first packet-aligned address, so their rounding depends on the
// buffer's address modulo the packet size (64 bytes with AVX-512, -march=native), while
// malloc only guarantees 16: the same input could give results differing in the last bits
// from one call to the next. Storage aligned to 64 bytes makes every block's alignment a
// function of its offset alone, so results are reproducible.
//
// Large buffers (factor panels, level systems: 256 KiB and more) are recycled: a freed one
// is kept, up to 64 MiB in all, and handed to the next request it fits (at most twice its
// size). Their pages stay mapped, so a solve that repeats the previous one's allocations
// takes no page faults for them (the C library returns such blocks to the system at once,
// and a first touch costs microseconds per page on virtual machines).
#pragma once
#include <Eigen/Core>
#include <cstddef>
#include <cstdlib>
#include <deque>
#include <mutex>
#include <new>
#include <utility>
#include <vector>

namespace shonan {

namespace aligned_detail {

constexpr std::size_t kAlign = 64;
constexpr std::size_t kRecycledFrom = std::size_t{1} << 18;  // bytes
#if defined(__SANITIZE_ADDRESS__)
constexpr std::size_t kKeptAtMost = 0;  // every block freed, so AddressSanitizer sees each use
#else
constexpr std::size_t kKeptAtMost = std::size_t{1} << 26;    // bytes, all kept blocks
#endif

// Blocks of `capacity` bytes, each preceded by a kAlign-byte header holding its capacity.
class Pool {
 public:
  static Pool& instance() {
    static Pool* pool = new Pool;  // never destroyed: buffers may be freed at exit
    return *pool;
  }

  void* take(std::size_t bytes) {
    if (bytes < kRecycledFrom) return raw(bytes);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto best = kept_.end();
      for (auto it = kept_.begin(); it != kept_.end(); ++it)
        if (capacity(*it) >= bytes && capacity(*it) <= 2 * bytes &&
            (best == kept_.end() || capacity(*it) < capacity(*best)))
          best = it;
      if (best != kept_.end()) {
        char* block = *best;
        kept_bytes_ -= capacity(block);
        kept_.erase(best);
        return block + kAlign;
      }
    }
    const std::size_t rounded = (bytes + kAlign - 1) / kAlign * kAlign;
    char* block = static_cast<char*>(std::aligned_alloc(kAlign, rounded + kAlign));
    if (!block) throw std::bad_alloc();
    *reinterpret_cast<std::size_t*>(block) = rounded;
    return block + kAlign;
  }

  void give(void* p, std::size_t bytes) {
    if (!p) return;
    if (bytes < kRecycledFrom) return std::free(p);
    char* block = static_cast<char*>(p) - kAlign;
    const std::size_t size = capacity(block);
    std::lock_guard<std::mutex> lock(mutex_);
    if (size > kKeptAtMost) return std::free(block);
    while (kept_bytes_ + size > kKeptAtMost) {  // the oldest go first
      kept_bytes_ -= capacity(kept_.front());
      std::free(kept_.front());
      kept_.pop_front();
    }
    try {
      kept_.push_back(block);
      kept_bytes_ += size;
    } catch (const std::bad_alloc&) {
      std::free(block);
    }
  }

 private:
  static std::size_t capacity(const char* block) { return *reinterpret_cast<const std::size_t*>(block); }

  static void* raw(std::size_t bytes) {
    void* p = std::aligned_alloc(kAlign, (bytes + kAlign - 1) / kAlign * kAlign);
    if (!p && bytes) throw std::bad_alloc();
    return p;
  }

  std::mutex mutex_;
  std::deque<char*> kept_;
  std::size_t kept_bytes_ = 0;
};

}  // namespace aligned_detail

// 64-byte aligned storage from the recycling pool; elements value-initialized as by
// std::allocator.
template <typename T>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <typename U>
  AlignedAllocator(const AlignedAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    return static_cast<T*>(aligned_detail::Pool::instance().take(n * sizeof(T)));
  }
  void deallocate(T* p, std::size_t n) noexcept {
    aligned_detail::Pool::instance().give(p, n * sizeof(T));
  }
  template <typename U>
  bool operator==(const AlignedAllocator<U>&) const noexcept { return true; }
  template <typename U>
  bool operator!=(const AlignedAllocator<U>&) const noexcept { return false; }
};

// The same, whose value-initialization (resize(n), vector(n)) leaves the elements
// uninitialized: for buffers that are written before they are read.
template <typename T>
struct UninitializedAllocator : AlignedAllocator<T> {
  template <typename U>
  struct rebind {
    using other = UninitializedAllocator<U>;
  };
  UninitializedAllocator() = default;
  template <typename U>
  UninitializedAllocator(const UninitializedAllocator<U>&) noexcept {}
  template <typename U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <typename U, typename... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

using AlignedDoubles = std::vector<double, AlignedAllocator<double>>;
using UninitializedAlignedDoubles = std::vector<double, UninitializedAllocator<double>>;
}  // namespace shonan
