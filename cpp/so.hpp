// SO(p) algebra in GTSAM's Hat basis (gtsam/geometry/SOn.cpp, SO<N>::Hat).
#pragma once
#include <Eigen/Dense>
#include <vector>

namespace shonan {

using Matrix = Eigen::MatrixXd;
using Vector = Eigen::VectorXd;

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

}  // namespace shonan
