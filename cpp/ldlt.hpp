// Sparse LDL^T (Eigen's SimplicialLDLT, AMD ordering) with its inertia: the number of
// negative pivots equals the number of negative eigenvalues (Sylvester's law of inertia),
// so a factorization of C - sigma I with all pivots positive proves lambda_min(C) > sigma.
#pragma once
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "backward_error.hpp"

namespace shonan {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

class SparseLDLT {
 public:
  explicit SparseLDLT(const SparseMatrix& A) : n_(A.rows()) {
    solver_.compute(A);
    ok_ = solver_.info() == Eigen::Success;
    if (ok_) {
      const Eigen::VectorXd& D = solver_.vectorD();
      negative_ = static_cast<long>((D.array() <= 0.0).count());
      min_pivot_ = D.minCoeff();
      error_bound_ = backward_error_bound(D);
      // A non-finite pivot or bound (overflow, NaN in A) proves nothing about the inertia.
      ok_ = D.allFinite() && std::isfinite(error_bound_);
    }
  }
  // False when a zero or non-finite pivot (or an overflowing error bound) stopped the proof.
  bool ok() const { return ok_; }
  long negative_pivots() const { return negative_; }
  double min_pivot() const { return min_pivot_; }
  // Bound on ||E||_2 with L D L^T = P A P^T + E exactly (demmel_backward_error_bound).
  // Only meaningful when all pivots > 0.
  double error_bound() const { return error_bound_; }
  Eigen::MatrixXd solve(const Eigen::Ref<const Eigen::MatrixXd>& b) const {
    if (!ok_) throw std::runtime_error("SparseLDLT: factorization failed (zero or non-finite pivot)");
    if (b.rows() != n_) throw std::invalid_argument("SparseLDLT.solve: wrong number of rows");
    return solver_.solve(b);
  }

 private:
  Eigen::Index n_;
  Eigen::SimplicialLDLT<SparseMatrix, Eigen::Lower, Eigen::AMDOrdering<int>> solver_;
  bool ok_ = false;
  long negative_ = 0;
  double min_pivot_ = 0.0;
  double error_bound_ = 0.0;

  double backward_error_bound(const Eigen::VectorXd& D) const {
    return demmel_backward_error_bound(solver_.matrixL().nestedExpression(), D);
  }
};

}  // namespace shonan
