// SO(p) algebra in GTSAM's Hat basis (gtsam/geometry/SOn.cpp, SO<N>::Hat).
#pragma once
#include <Eigen/Dense>
#include <cmath>
#include <vector>

#include "types.hpp"

namespace shonan {

// One generator G_k of so(p): G_k(row, col) = +1, G_k(col, row) = -1.
struct Generator {
  int row;
  int col;
};

inline int so_dim(int p) { return p * (p - 1) / 2; }

// Generators in GTSAM's recursive order: Hat(xi) = sum_k xi_k G_k, where the last
// (p-1)(p-2)/2 coordinates fill the top-left so(p-1) block and the first p-1
// coordinates fill the last row and column with alternating signs.
inline std::vector<Generator> so_generators(int p) {
  std::vector<Generator> gens(so_dim(p));
  int offset = 0;  // index of xi(0) for the current level
  for (int n = p; n >= 2; --n) {
    const int dim = so_dim(n);
    if (n == 2) {
      gens[offset] = {1, 0};  // X(1,0) = xi
    } else {
      double sign = (dim % 2 == 0) ? 1.0 : -1.0;  // pow(-1, dim)
      for (int i = 0; i < n - 1; ++i) {
        const int j = n - 2 - i;
        // X(n-1, j) = -sign * xi(i)
        gens[offset + i] = (-sign > 0) ? Generator{n - 1, j} : Generator{j, n - 1};
        sign = -sign;
      }
    }
    offset += n - 1;
  }
  return gens;
}

inline Matrix so_hat(const Vector& xi, int p) {
  Matrix X = Matrix::Zero(p, p);
  const auto gens = so_generators(p);
  for (int k = 0; k < static_cast<int>(gens.size()); ++k) {
    X(gens[k].row, gens[k].col) += xi(k);
    X(gens[k].col, gens[k].row) -= xi(k);
  }
  return X;
}

// Newton steps of polar_rotation3 at most, and the conditioning it accepts:
// det M / (||M||_F / sqrt 3)^3 (1 for a rotation's multiple, 0 for a singular block).
constexpr int kPolarSteps = 12;
constexpr double kPolarMinDet = 1e-4;

// The nearest rotation (Frobenius) to the 3 x 3 matrix M (row-major in, R row-major out)
// where det M > 0: the orthogonal polar factor U V^T by the scaled Newton iteration
// X <- (g X + (g X)^-T) / 2, g = (||X^-1||_F / ||X||_F)^(1/2) (Higham, Functions of
// Matrices, ch. 8), with cofactor inverses. Returns true (R written) when det M is at least
// kPolarMinDet of a rotation's (relative to its norm) and a step moved X by under 1e-15,
// i.e. to rounding; false (R untouched) for reflections, near-singular or non-finite
// blocks, which need the SVD.
inline bool polar_rotation3(const double* M, double* R) {
  using Mat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  const Eigen::Map<const Mat3> A(M);
  const double scale = std::sqrt(A.squaredNorm() / 3.0);
  if (!(A.determinant() >= kPolarMinDet * scale * scale * scale)) return false;
  Mat3 X = A / scale;
  for (int k = 0; k < kPolarSteps; ++k) {
    Mat3 cofactor;  // det(X) X^-T: column c is the cross product of the other two columns
    for (int c = 0; c < 3; ++c) cofactor.col(c) = X.col((c + 1) % 3).cross(X.col((c + 2) % 3));
    const Mat3 inverse_t = cofactor / ((X.array() * cofactor.array()).sum() / 3.0);
    const double g = std::sqrt(std::sqrt(inverse_t.squaredNorm() / X.squaredNorm()));
    const Mat3 step = 0.5 * (g * X + inverse_t / g);
    const double change = (step - X).cwiseAbs().maxCoeff();
    X = step;
    if (change <= 1e-15) {
      Eigen::Map<Mat3> out(R);
      out = X;
      return true;
    }
  }
  return false;
}

}  // namespace shonan
