// Cayley local coordinates of SO(p), as GTSAM's SOn chart (SOn::ChartAtOrigin::Local),
// with the exact Jacobian with respect to a right perturbation A <- A (I + [xi]).
#pragma once
#include "so.hpp"

namespace shonan {

// c(A) = 2 vee((A - I)(A + I)^{-1}); dc/dxi_k = 4 vee((A + I)^{-1} A G_k (A + I)^{-1}).
inline void cayley_local(const Matrix& A, const std::vector<Generator>& gens, Vector& c,
                         Matrix* J) {
  const int p = static_cast<int>(A.rows());
  const int D = static_cast<int>(gens.size());
  const Matrix I = Matrix::Identity(p, p);
  const Matrix W = (A + I).partialPivLu().inverse();
  const Matrix X = (A - I) * W;
  c.resize(D);
  for (int k = 0; k < D; ++k) c(k) = 2.0 * X(gens[k].row, gens[k].col);
  if (!J) return;
  J->resize(D, D);
  const Matrix WA = W * A;
  for (int k = 0; k < D; ++k) {
    const int r = gens[k].row, col = gens[k].col;
    // W A G_k W = WA(:, r) W(col, :) - WA(:, col) W(r, :)
    const Matrix Y = WA.col(r) * W.row(col) - WA.col(col) * W.row(r);
    for (int m = 0; m < D; ++m) (*J)(m, k) = 4.0 * Y(gens[m].row, gens[m].col);
  }
}

}  // namespace shonan
