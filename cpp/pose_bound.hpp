// The pose certificate's entrywise a-priori residual bound (shonan_gtsam.poses.
// weighted_backward_bound, docs/certification.md "The pose-graph bound"): for a Cholesky
// factor P A P^T = L L^T + E and weights w >= 0 on A's rows,
//   sum_ab w_a w_b |E_ab| <= sum_k c_k^2,  c_k = sum_a |L_ak| w_perm(a) gamma_{r_a + 1}^(1/2),
// r_a the entries of row a of L (Higham, Thm 10.3, entrywise, with gamma_{min(r_a, r_b) + 1}
// <= (gamma_{r_a + 1} gamma_{r_b + 1})^(1/2)). Every float operation is rounded up.
#pragma once
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "cholesky.hpp"

namespace shonan {

inline double weighted_backward_bound(const SupernodalCholesky& factor, const double* weight) {
  if (factor.info() != Eigen::Success)
    throw std::invalid_argument("weighted_backward_bound needs a positive definite factor");
  constexpr double u = std::numeric_limits<double>::epsilon() / 2;
  constexpr double inf = std::numeric_limits<double>::infinity();
  const auto up = [](double x) { return std::nextafter(x, inf); };
  const auto L = factor.matrixL();
  const int n = static_cast<int>(L.cols());
  const int* outer = L.outerIndexPtr();
  const int* inner = L.innerIndexPtr();
  const double* value = L.valuePtr();
  const int* perm = factor.permutationPinv().indices().data();   // (P A P^T) = A[perm][:, perm]
  std::vector<double> row(static_cast<std::size_t>(n), 0.0);
  for (int q = 0; q < outer[n]; ++q) row[inner[q]] += 1.0;       // r_a
  int longest = 1;
  for (int a = 0; a < n; ++a) {
    const double k = row[a] + 1.0;
    if (!(k * u < 0.01)) return inf;
    const double gamma = up(k * u / (1 - k * u) * (1 + 4 * u));   // >= gamma_{r_a + 1}
    const double w = weight[perm[a]];
    if (!(w >= 0) || !std::isfinite(w)) throw std::invalid_argument("weights must be finite and >= 0");
    row[a] = up(up(std::sqrt(gamma) * (1 + 2 * u)) * w * (1 + 2 * u));
  }
  double squares = 0.0;
  for (int k = 0; k < n; ++k) {
    double c = 0.0;
    for (int q = outer[k]; q < outer[k + 1]; ++q) c += std::abs(value[q]) * row[inner[q]];
    longest = std::max(longest, outer[k + 1] - outer[k]);
    squares += c * c;
  }
  // each column sum (<= longest products), its square and the sum of n squares, inflated
  const double terms = 2.0 * longest + n + 4;
  if (!(terms * u < 0.01)) return inf;
  return up(squares * (1 + 2 * up(terms * u / (1 - terms * u))) * (1 + 4 * u));
}

}  // namespace shonan
