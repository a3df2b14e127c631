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
#include "margin.hpp"
#include "types.hpp"

namespace shonan {

class SparseLDLT {
 public:
  explicit SparseLDLT(const SparseMatrix& A) : n_(A.rows()) {
    if (A.rows() != A.cols()) throw std::invalid_argument("SparseLDLT: A must be square");
    for (Index k = 0; k < A.nonZeros(); ++k)
      if (!std::isfinite(A.valuePtr()[k]))
        throw std::invalid_argument("SparseLDLT: A has a non-finite entry");
    solver_.compute(A);
    ok_ = solver_.info() == Eigen::Success;
    if (ok_) {
      const Vector& D = solver_.vectorD();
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
  // Rigorous bounds on E = P A P^T - L D L^T (margin.hpp), for the A that was factored or any
  // other of the same size: only its lower triangle is read, as the factorization reads it.
  // A bound below `budget` may come from the cheaper plain evaluation (margin.hpp).
  ResidualBound residual_bound(const SparseMatrix& A, double budget = 0.0) const {
    if (!ok_) throw std::runtime_error("SparseLDLT: factorization failed (zero pivot)");
    if (A.rows() != n_ || A.cols() != n_)
      throw std::invalid_argument("SparseLDLT.residual_bound: A has the wrong size");
    SparseMatrix permuted(n_, n_);
    permuted.selfadjointView<Eigen::Lower>() =
        A.selfadjointView<Eigen::Lower>().twistedBy(solver_.permutationP());
    permuted.makeCompressed();
    return shonan::residual_bound(permuted, solver_.matrixL().nestedExpression(),
                                  solver_.vectorD(), true, budget);
  }
  Matrix solve(const ConstRef& b) const {
    if (!ok_) throw std::runtime_error("SparseLDLT: factorization failed (zero or non-finite pivot)");
    if (b.rows() != n_) throw std::invalid_argument("SparseLDLT.solve: wrong number of rows");
    return solver_.solve(b);
  }

 private:
  Index n_;
  Eigen::SimplicialLDLT<SparseMatrix, Eigen::Lower, Eigen::AMDOrdering<int>> solver_;
  bool ok_ = false;
  long negative_ = 0;
  double min_pivot_ = 0.0;
  double error_bound_ = 0.0;

  double backward_error_bound(const Vector& D) const {
    return demmel_backward_error_bound(solver_.matrixL().nestedExpression(), D);
  }
};

}  // namespace shonan
