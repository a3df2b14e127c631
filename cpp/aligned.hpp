// Buffers that Eigen maps and reduces over. Eigen's vectorized reductions over a Map peel
// the elements before the first packet-aligned address, so their rounding depends on the
// buffer's address modulo the packet size (64 bytes with AVX-512, -march=native), while
// malloc only guarantees 16: the same input could give results differing in the last bits
// from one call to the next. Storage aligned to EIGEN_MAX_ALIGN_BYTES makes every block's
// alignment a function of its offset alone, so results are reproducible.
#pragma once
#include <Eigen/Core>
#include <utility>
#include <vector>

namespace shonan {
using AlignedDoubles = std::vector<double, Eigen::aligned_allocator<double>>;

// Eigen's aligned allocator whose value-initialization (resize(n), vector(n)) leaves the
// elements uninitialized: for buffers that are written before they are read.
template <typename T>
struct UninitializedAllocator : Eigen::aligned_allocator<T> {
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
using UninitializedAlignedDoubles = std::vector<double, UninitializedAllocator<double>>;
}  // namespace shonan
