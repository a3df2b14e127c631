// Validation of the arguments the bindings receive from Python, before a kernel can read
// out of bounds, trip an Eigen assertion or turn NaN into a "proof": a malformed argument
// throws std::invalid_argument (a Python ValueError), an index outside its range
// std::out_of_range (a Python IndexError), as Python's own sequences do.
#pragma once
#include <Eigen/Sparse>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace shonan {

// A square, non-empty, compressed sparse matrix with finite values and, in each column,
// strictly increasing row indices inside [0, rows) (no duplicate entries). `what` names
// the argument in the message.
template <class Sparse>
void check_sparse_matrix(const Sparse& A, const std::string& what) {
  if (A.rows() != A.cols() || A.rows() == 0)
    throw std::invalid_argument(what + " must be square and non-empty, got " +
                                std::to_string(A.rows()) + " x " + std::to_string(A.cols()));
  if (!A.isCompressed()) throw std::invalid_argument(what + " must be in compressed storage");
  const auto* outer = A.outerIndexPtr();
  const auto* inner = A.innerIndexPtr();
  const double* values = A.valuePtr();
  if (outer[0] != 0) throw std::invalid_argument(what + ": column pointers must start at 0");
  for (Eigen::Index j = 0; j < A.outerSize(); ++j) {
    if (outer[j + 1] < outer[j])
      throw std::invalid_argument(what + ": column pointers must not decrease");
    for (auto k = outer[j]; k < outer[j + 1]; ++k) {
      if (inner[k] < 0 || inner[k] >= A.innerSize())
        throw std::invalid_argument(what + ": row index out of range in column " +
                                    std::to_string(j));
      if (k > outer[j] && inner[k] <= inner[k - 1])
        throw std::invalid_argument(what + ": duplicate entries in column " +
                                    std::to_string(j) + " (sum them first)");
      if (!std::isfinite(values[k]))
        throw std::invalid_argument(what + ": non-finite entry in column " + std::to_string(j));
    }
  }
}

// An index given as int64 that must lie in [0, n); returned as int (n <= INT_MAX).
// Outside: std::out_of_range (IndexError) naming `what`, the index and the range.
inline int checked_index(std::int64_t k, std::int64_t n, const char* what) {
  if (k < 0 || k >= n)
    throw std::out_of_range(std::string(what) + " " + std::to_string(k) + " outside [0, " +
                            std::to_string(n) + ")");
  return static_cast<int>(k);
}

// Every one of `count` doubles at `data` is finite.
inline void check_finite(const double* data, std::size_t count, const char* what) {
  for (std::size_t k = 0; k < count; ++k)
    if (!std::isfinite(data[k]))
      throw std::invalid_argument(std::string(what) + " must be finite (entry " +
                                  std::to_string(k) + ")");
}

}  // namespace shonan
