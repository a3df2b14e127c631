// Rounding margin of a computed Cholesky factorization, shared by every factorization that
// proves positive definiteness (SparseLDLT, SupernodalCholesky).
#pragma once
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "types.hpp"

namespace shonan {

// Bound on ||E||_2 with L D L^T = P A P^T + E exactly, for a factorization computed in
// floating point with all pivots positive: Demmel's componentwise bound for Cholesky
// (Higham, Accuracy and Stability, Thm 10.3), |E| <= gamma_{k+1} |L| |D| |L|^T with k the
// longest inner product (any summation order, blocked algorithms included), and
// || |L| |D|^{1/2} ||_2^2 <= || . ||_1 || . ||_inf. L is lower triangular CSC; its diagonal
// is taken as stored, and as 1 where not stored (unit LDL^T). For L L^T pass D = ones.
inline double demmel_backward_error_bound(const SparseMatrix& L, const Vector& D) {
  const Index n = L.cols();
  if (L.rows() != n || D.size() != n)
    throw std::invalid_argument("backward error bound: L must be square and match D");
  const Vector root = D.cwiseAbs().cwiseSqrt();
  Vector col_sum = Vector::Zero(n), row_sum = Vector::Zero(n);
  std::vector<long> row_terms(static_cast<std::size_t>(n), 1);
  std::vector<char> stored_diagonal(static_cast<std::size_t>(n), 0);
  long max_terms = 1;
  for (Index j = 0; j < n; ++j) {
    long col_terms = 1;
    for (SparseMatrix::InnerIterator it(L, j); it; ++it) {
      const Index i = it.row();
      const double a = std::abs(it.value()) * root(j);
      col_sum(j) += a;
      row_sum(i) += a;
      if (i == j) {
        stored_diagonal[static_cast<std::size_t>(j)] = 1;
      } else {
        ++col_terms;
        ++row_terms[static_cast<std::size_t>(i)];
      }
    }
    max_terms = std::max(max_terms, col_terms);
  }
  for (Index j = 0; j < n; ++j)
    if (!stored_diagonal[static_cast<std::size_t>(j)]) {
      col_sum(j) += root(j);
      row_sum(j) += root(j);
    }
  for (long t : row_terms) max_terms = std::max(max_terms, t);
  if (n == 0) return 0.0;
  const double u = std::numeric_limits<double>::epsilon() / 2;
  const double gamma = (max_terms + 1) * u / (1 - (max_terms + 1) * u);
  return gamma * col_sum.maxCoeff() * row_sum.maxCoeff();
}

}  // namespace shonan
