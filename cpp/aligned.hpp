// Buffers that Eigen maps and reduces over. Eigen's vectorized reductions over a Map peel
// the elements before the first packet-aligned address, so their rounding depends on the
// buffer's address modulo the packet size (64 bytes with AVX-512, -march=native), while
// malloc only guarantees 16: the same input could give results differing in the last bits
// from one call to the next. Storage aligned to EIGEN_MAX_ALIGN_BYTES makes every block's
// alignment a function of its offset alone, so results are reproducible.
#pragma once
#include <Eigen/Core>
#include <vector>

namespace shonan {
using AlignedDoubles = std::vector<double, Eigen::aligned_allocator<double>>;
}  // namespace shonan
