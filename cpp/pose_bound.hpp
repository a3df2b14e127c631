// The pose certificate's entrywise a-priori residual bound (shonan_gtsam.poses.
// weighted_backward_bound, docs/certification.md "The pose-graph bound"): for a Cholesky
// factor P A P^T = L L^T + E and weights w >= 0 on A's rows,
//   sum_ab w_a w_b |E_ab| <= sum_k c_k^2,  c_k = sum_a |L_ak| w_perm(a) gamma_{r_a + 1}^(1/2),
// r_a the entries of row a of L (cholesky_backward_bound, cpp/margin.hpp, with A's weights
// taken to L's rows).
#pragma once
#include <stdexcept>
#include <vector>

#include "cholesky.hpp"

namespace shonan {

inline double weighted_backward_bound(const SupernodalCholesky& factor, const double* weight) {
  if (factor.info() != Eigen::Success)
    throw std::invalid_argument("weighted_backward_bound needs a positive definite factor");
  const int n = static_cast<int>(factor.rows());
  const int* perm = factor.permutationPinv().indices().data();   // (P A P^T) = A[perm][:, perm]
  std::vector<double> row_weight(static_cast<std::size_t>(n));
  for (int a = 0; a < n; ++a) row_weight[a] = weight[perm[a]];
  return factor.backward_bound(row_weight.data()).abs_sum;
}

}  // namespace shonan
