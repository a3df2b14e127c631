// Lifted Shonan residual e = vec(Q_j P - Q_i P R_ij) and its Jacobians (Shonan eq. 44-49)
// with respect to right perturbations Q <- Q (I + [xi]) in GTSAM's so(p) basis.
#pragma once
#include <memory>
#include <stdexcept>

#include "so.hpp"
#include "types.hpp"

namespace shonan {

// Residual vec(Q_j P - Q_i P R_ij), column-major, length p*d, written into e.
inline void shonan_error(const ConstRef& Qi, const ConstRef& Qj, const ConstRef& Rij,
                         Eigen::Ref<Vector> e) {
  const Index d = Rij.rows();
  e.reshaped(Qi.rows(), d) = Qj.leftCols(d) - Qi.leftCols(d) * Rij;
}

// Jacobians (eq. 47-48): column k of H_j is vec(Q_j G_k P), of H_i is -vec(Q_i G_k P R_ij).
// Q G_k has column `col` = Q(:, row) and column `row` = -Q(:, col); only those < d survive P.
// Written as plain loops: the expressions are tiny and this is the factors' hot path.
inline void shonan_jacobians(const ConstRef& Qi, const ConstRef& Qj, const ConstRef& Rij,
                             const std::vector<Generator>& gens, Eigen::Ref<Matrix> Hi,
                             Eigen::Ref<Matrix> Hj) {
  const Index p = Qi.rows(), d = Rij.rows();
  Hi.setZero();
  Hj.setZero();
  const double* qi = Qi.data();
  const double* qj = Qj.data();
  for (Index k = 0; k < static_cast<Index>(gens.size()); ++k) {
    const Index r = gens[k].row, c = gens[k].col;
    double* hj = Hj.col(k).data();
    double* hi = Hi.col(k).data();
    if (c < d)
      for (Index a = 0; a < p; ++a) hj[c * p + a] = qj[r * p + a];
    if (r < d)
      for (Index a = 0; a < p; ++a) hj[r * p + a] = -qj[c * p + a];
    for (Index col = 0; col < d; ++col) {
      const double wc = c < d ? -Rij(c, col) : 0.0;  // -(row c of R_ij) * Q_i(:, r)
      const double wr = r < d ? Rij(r, col) : 0.0;   // +(row r of R_ij) * Q_i(:, c)
      for (Index a = 0; a < p; ++a) hi[col * p + a] = wc * qi[r * p + a] + wr * qi[c * p + a];
    }
  }
}

// Buffers for the error (p*d x 1) and Jacobians (p*d x p(p-1)/2) of one level, shared by
// its edge kernels; the memory belongs to the caller (numpy arrays on the Python side).
struct LevelBuffers {
  LevelBuffers(int p, int d, double* e, double* Hi, double* Hj)
      : p(p), d(d), gens(so_generators(p)), e(e, p * d, 1), Hi(Hi, p * d, so_dim(p)),
        Hj(Hj, p * d, so_dim(p)) {
    if (d < 1 || d > p) throw std::invalid_argument("LevelBuffers needs 1 <= d <= p");
  }
  int p, d;
  std::vector<Generator> gens;
  Eigen::Map<Matrix> e, Hi, Hj;
};

// One measurement R_ij of a level: evaluates into the level's shared buffers.
class ShonanEdgeKernel {
 public:
  ShonanEdgeKernel(const Matrix& Rij, std::shared_ptr<LevelBuffers> buffers)
      : Rij_(Rij), buffers_(std::move(buffers)) {
    if (Rij_.rows() != buffers_->d || Rij_.cols() != buffers_->d)
      throw std::invalid_argument("R_ij must be d x d for the level's buffers");
  }
  void error(const ConstRef& Qi, const ConstRef& Qj) const {
    check(Qi, Qj);
    shonan_error(Qi, Qj, Rij_, buffers_->e.reshaped());
  }
  void linearize(const ConstRef& Qi, const ConstRef& Qj) const {
    error(Qi, Qj);
    shonan_jacobians(Qi, Qj, Rij_, buffers_->gens, buffers_->Hi, buffers_->Hj);
  }

 private:
  void check(const ConstRef& Qi, const ConstRef& Qj) const {
    const int p = buffers_->p;
    if (Qi.rows() != p || Qi.cols() != p || Qj.rows() != p || Qj.cols() != p)
      throw std::invalid_argument("Q_i and Q_j must be p x p for the factor's level p");
  }
  Matrix Rij_;
  std::shared_ptr<LevelBuffers> buffers_;
};

}  // namespace shonan
