// Block coordinate descent on the SDP relaxation of rotation averaging (Eriksson, Olsson,
// Kahl and Chin, "Rotation averaging and strong duality", CVPR 2018, Alg. 1: the row-by-row
// method of Wen et al. applied to  max tr(W Z)  s.t.  Z >= 0, Z_kk = I_d).
//
// With the other blocks fixed, the k-th block column y = Z_{-k,k} only has to keep Z PSD,
// i.e. y^T B^+ y <= I with y in range(B), B = Z_{-k,-k} (Schur complement). The objective is
// 2 tr(W_k^T y) with W_k = W_{-k,k}, so the maximizer is
//     y = B W_k S^{-1/2},   S = W_k^T B W_k,
// (pseudo-inverse square root when S is singular). W is sparse (block (j, k) nonzero only
// for neighbours j of k), so one update costs O(n deg(k) d^2).
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <stdexcept>

#include "types.hpp"

namespace shonan {

// Adjacency of the data matrix W in CSR form: for node k, entries start[k] .. start[k+1]-1
// give a neighbour j = neighbour[e] and the d x d block W_jk stored column-major at
// blocks + e d^2.
struct BlockAdjacency {
  const std::int64_t* start;
  const std::int64_t* neighbour;
  const double* blocks;
  Index n;
  Index d;
};

// S^{-1/2} of a symmetric PSD d x d matrix, inverting only eigenvalues above a relative floor.
inline Matrix inverse_sqrt_psd(const Matrix& S) {
  Eigen::SelfAdjointEigenSolver<Matrix> eig(S);
  const Vector& values = eig.eigenvalues();
  const double floor = 1e-14 * std::max(values.cwiseAbs().maxCoeff(), 1e-300);
  Vector inv = Vector::Zero(values.size());
  for (Index a = 0; a < values.size(); ++a)
    if (values(a) > floor) inv(a) = 1.0 / std::sqrt(values(a));
  return eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose();
}

// tr(W Z) = sum_k sum_j tr(W_jk^T Z_jk).
inline double trace_WZ(const ConstRef& Z, const BlockAdjacency& W) {
  const Index d = W.d;
  double value = 0.0;
  for (Index k = 0; k < W.n; ++k)
    for (std::int64_t e = W.start[k]; e < W.start[k + 1]; ++e) {
      const ConstMatrixMap Wjk(W.blocks + e * d * d, d, d);
      value += (Wjk.array() * Z.block(W.neighbour[e] * d, k * d, d, d).array()).sum();
    }
  return value;
}

// True once `seconds` (<= 0: at once) have passed since the construction; never for
// seconds >= 1e9 (inf included: no overflow of the clock's integer ticks).
class Timer {
 public:
  explicit Timer(double seconds) : unlimited_(seconds >= 1e9) {
    if (!unlimited_)
      stop_ = std::chrono::steady_clock::now() +
              std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                  std::chrono::duration<double>(std::max(seconds, 0.0)));
  }
  bool expired() const { return !unlimited_ && std::chrono::steady_clock::now() >= stop_; }

 private:
  bool unlimited_;
  std::chrono::steady_clock::time_point stop_{};
};

// `sweeps` passes of the block update over k = 0 .. n-1, in place on the dense symmetric
// Z (dn x dn, column-major), stopping before any update once `seconds` have passed (each
// update keeps Z feasible: PSD with identity diagonal blocks). Returns tr(W Z) at the end.
inline double bcd_sweeps(Eigen::Ref<Matrix> Z, const BlockAdjacency& W, int sweeps,
                         double seconds = INFINITY) {
  const Index n = W.n, d = W.d, N = n * d;
  if (Z.rows() != N || Z.cols() != N) throw std::invalid_argument("Z must be dn x dn");
  const Timer timer(seconds);
  Matrix y(N, d), S(d, d);
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    for (Index k = 0; k < n; ++k) {
      if (timer.expired()) return trace_WZ(Z, W);
      y.setZero();
      for (std::int64_t e = W.start[k]; e < W.start[k + 1]; ++e) {
        const ConstMatrixMap Wjk(W.blocks + e * d * d, d, d);
        y.noalias() += Z.middleCols(W.neighbour[e] * d, d) * Wjk;
      }
      y.middleRows(k * d, d).setZero();            // B = Z_{-k,-k}: row block k excluded
      S.setZero();
      for (std::int64_t e = W.start[k]; e < W.start[k + 1]; ++e) {
        const ConstMatrixMap Wjk(W.blocks + e * d * d, d, d);
        S.noalias() += Wjk.transpose() * y.middleRows(W.neighbour[e] * d, d);
      }
      y = y * inverse_sqrt_psd(0.5 * (S + S.transpose()));
      y.middleRows(k * d, d).setIdentity();
      Z.middleCols(k * d, d) = y;
      Z.middleRows(k * d, d) = y.transpose();
    }
  }
  return trace_WZ(Z, W);
}

}  // namespace shonan
