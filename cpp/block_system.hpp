// The damped normal equations of a least-squares problem on a node graph, as both level
// solvers assemble them (cpp/level_solver.hpp: SO(p)^n; cpp/pose_level.hpp: St(d, p)^n x
// R^{pn}): the lower triangle of a symmetric matrix with one w x w block per node and one per
// adjacent pair (repeated edges share theirs), values assembled per linearization, and the
// damped copy H + lambda I factored by the SupernodalCholesky on one symbolic analysis.
#pragma once
#include <Eigen/Sparse>
#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "aligned.hpp"
#include "cholesky.hpp"
#include "so.hpp"
#include "types.hpp"

namespace shonan {

// A non-zero column of G_k P (P = [I_d; 0]): (G_k P) e_col = sign e_u.
struct Column {
  int col, u;
  double sign;
};

// Per generator G = e_row e_col^T - e_col e_row^T (G e_col = e_row, G e_row = -e_col), the
// at most two non-zero columns of G P, and their count.
inline void active_columns(const std::vector<Generator>& gens, int d,
                           std::vector<std::array<Column, 2>>& active, std::vector<int>& count) {
  active.clear();
  count.clear();
  for (const Generator& g : gens) {
    std::array<Column, 2> columns{};
    int c = 0;
    if (g.col < d) columns[c++] = {g.col, g.row, 1.0};
    if (g.row < d) columns[c++] = {g.row, g.col, -1.0};
    active.push_back(columns);
    count.push_back(c);
  }
}

// One edge's rotation terms, shared by the level solvers (cpp/level_solver.hpp,
// cpp/pose_level.hpp). From Fi = Q_i^T E R^T, Fj = Q_j^T E, cross = Q_i^T Q_j, M = R R^T and
// the grams Gi = Q_i^T Q_i, Gj = Q_j^T Q_j: per generator k (G_k P with the signed unit
// columns active[k]) the gradient sums gi_k = sum_s sign_s Fi(u_s, col_s) and gj_k, and w times
// the edge's blocks of J^T J in the top-left corners of Hii, Hjj (lower triangles) and Hij.
template <class Dense, class Gram, class Square, class Rotation, class Vec, class Block>
void rotation_terms(const std::vector<std::array<Column, 2>>& active,
                    const std::vector<int>& count, double w, const Dense& Fi, const Dense& Fj,
                    const Gram& cross, const Gram& Gi, const Gram& Gj, const Square& M,
                    const Rotation& R, Vec& gi, Vec& gj, Block& Hii, Block& Hjj, Block& Hij) {
  const int D = static_cast<int>(count.size());
  for (int a = 0; a < D; ++a) {
    const Column* ka = active[a].data();
    const int na = count[a];
    gi(a) = gj(a) = 0.0;
    for (int s = 0; s < na; ++s) {
      gi(a) += ka[s].sign * Fi(ka[s].u, ka[s].col);
      gj(a) += ka[s].sign * Fj(ka[s].u, ka[s].col);
    }
    for (int b = 0; b < D; ++b) {
      const Column* kb = active[b].data();
      const int nb = count[b];
      double ii = 0.0, jj = 0.0, ij = 0.0;
      for (int s = 0; s < na; ++s)
        for (int t = 0; t < nb; ++t) {
          const double st = ka[s].sign * kb[t].sign;
          const int u = ka[s].u, v = kb[t].u, x = ka[s].col, y = kb[t].col;
          ij += st * cross(u, v) * R(x, y);
          if (b > a) continue;
          ii += st * Gi(u, v) * M(y, x);
          if (x == y) jj += st * Gj(u, v);
        }
      Hij(a, b) = -w * ij;
      if (b <= a) {
        Hii(a, b) = w * ii;
        Hjj(a, b) = w * jj;
      }
    }
  }
}

// <M, G_k G_l> with G = e_r e_c^T - e_c e_r^T, M given entrywise.
template <class Entry>
double generator_product(const Entry& M, const Generator& gk, const Generator& gl) {
  const int r = gk.row, c = gk.col, s = gl.row, t = gl.col;
  double v = 0.0;
  if (c == s) v += M(r, t);
  if (c == t) v -= M(r, s);
  if (r == s) v -= M(c, t);
  if (r == t) v += M(c, s);
  return v;
}

// B[k, l] = 0.5 <[W, 0], G_k G_l + G_l G_k> for W (p x d): the second-order term of the
// Cayley retraction Q cay(sum x_k G_k) P = Q (I + X + X^2 / 2 + ...) P against the
// Euclidean gradient Q W of the cost in S = Q P (factors.second_order_blocks).
inline void second_order_block(const ConstMatrixMap& W, const std::vector<Generator>& gens,
                               Matrix& B) {
  const int d = static_cast<int>(W.cols());
  const int D = static_cast<int>(gens.size());
  const auto M = [&](int r, int c) { return c < d ? W(r, c) : 0.0; };
  B.resize(D, D);
  for (int k = 0; k < D; ++k)
    for (int l = 0; l <= k; ++l) {
      B(k, l) = 0.5 * (generator_product(M, gens[k], gens[l]) +
                       generator_product(M, gens[l], gens[k]));
      B(l, k) = B(k, l);
    }
}

class BlockSystem {
 public:
  BlockSystem() = default;

  // The pattern of n nodes with w x w blocks and edges (i[k], j[k]) (indices in 0..n-1, no
  // self-loops, checked by the caller). analysis: a symbolic analysis of the node graph to
  // share: itself where its blocks are w x w, else its node ordering (another block size,
  // CholeskyAnalysis::analyse_like); or null to analyse (and order) the pattern here.
  BlockSystem(int n, const std::vector<int>& i, const std::vector<int>& j, int w,
              SupernodalCholesky::Analysis analysis)
      : w_(w) {
    build(n, i, j);
    if (!analysis) {
      factorization_.setBlockSize(w_).analyzePattern(A_);
    } else if (analysis->N % analysis->block || analysis->N / analysis->block != n) {
      throw std::invalid_argument("the shared analysis is of " +
                                  std::to_string(analysis->N / analysis->block) +
                                  " nodes, the level's system of " + std::to_string(n));
    } else if (analysis->block == w_) {
      factorization_ = SupernodalCholesky(std::move(analysis));
    } else {
      factorization_.analyzePatternLike(A_, w_, *analysis);
    }
  }

  int block() const { return w_; }
  Index size() const { return A_.rows(); }
  const SparseMatrix& pattern() const { return A_; }
  const AlignedDoubles& values() const { return values_; }
  const std::vector<int>& diagonal() const { return diagonal_; }
  const SupernodalCholesky& factorization() const { return factorization_; }
  void clear() { std::fill(values_.begin(), values_.end(), 0.0); }

  // Lower triangle of the symmetric r x r block M (r <= w) added at the top left of node c's
  // diagonal block.
  template <class Block>
  void add_diagonal_block(int c, const Eigen::MatrixBase<Block>& M) {
    const int* outer = A_.outerIndexPtr();
    const int r = static_cast<int>(M.rows());
    for (int a = 0; a < r; ++a) {
      double* column = values_.data() + outer[c * w_ + a];
      for (int b = a; b < r; ++b) column[b - a] += M(b, a);
    }
  }

  // Block (i, j) = Hij (w x w) of edge k added at its lower-triangle place (max, min).
  template <class Block>
  void add_edge_block(std::size_t k, int i, int j, const Eigen::MatrixBase<Block>& Hij) {
    const int lo = std::min(i, j);
    const bool transpose = i < j;   // the lower block is (j, i) = Hij^T
    const int* outer = A_.outerIndexPtr();
    for (int a = 0; a < w_; ++a) {
      double* rows = values_.data() + outer[lo * w_ + a] + (w_ - a) + edge_offset_[k];
      for (int b = 0; b < w_; ++b) rows[b] += transpose ? Hij(a, b) : Hij(b, a);
    }
  }

  // Numeric factorization of the assembled values + lambda I; false where that matrix is
  // not positive definite.
  bool factor(double lambda) {
    std::copy(values_.begin(), values_.end(), A_.valuePtr());
    for (int pos : diagonal_) A_.valuePtr()[pos] += lambda;
    factorization_.factorize(A_);
    return factorization_.info() == Eigen::Success;
  }

  // The lower triangle with the assembled (undamped) values.
  SparseMatrix matrix() const {
    SparseMatrix H = A_;
    std::copy(values_.begin(), values_.end(), H.valuePtr());
    return H;
  }

  // y = A x for the symmetric A whose lower triangle has this pattern and these values.
  Vector symmetric_product(const AlignedDoubles& values, const Vector& x) const {
    Vector y = Vector::Zero(x.size());
    const int* outer = A_.outerIndexPtr();
    const int* inner = A_.innerIndexPtr();
    for (Index j = 0; j < A_.cols(); ++j) {
      double sum = 0.0;
      const double xj = x[j];
      for (int e = outer[j]; e < outer[j + 1]; ++e) {
        const int i = inner[e];
        y[i] += values[e] * xj;
        if (i != j) sum += values[e] * x[i];
      }
      y[j] += sum;
    }
    return y;
  }

  // Predicted multiply-adds and peak bytes of one factorization (symbolic analysis), and
  // the stored entries (lower triangle).
  double factor_flops() const { return factorization_.flops(); }
  double factor_bytes() const { return factorization_.analysis()->factorization_bytes(); }
  long nonzeros() const { return static_cast<long>(A_.nonZeros()); }

 private:
  int w_ = 0;
  SparseMatrix A_;                  // lower triangle, on the node graph's block pattern
  AlignedDoubles values_;           // the assembled values
  std::vector<int> diagonal_;       // value positions of the diagonal
  std::vector<int> edge_offset_;    // per edge: its off-diagonal block's row offset
  SupernodalCholesky factorization_;

  // Block column c holds, for each local column a, the rows c w + a .. c w + w - 1 of its
  // diagonal block and then the w rows of each neighbour r > c in increasing order.
  void build(int n, const std::vector<int>& i, const std::vector<int>& j) {
    const std::size_t m = i.size();
    std::vector<std::int64_t> pairs(m);
    for (std::size_t k = 0; k < m; ++k) {
      const std::int64_t lo = std::min(i[k], j[k]), hi = std::max(i[k], j[k]);
      pairs[k] = lo * n + hi;
    }
    std::vector<std::int64_t> unique = pairs;
    std::sort(unique.begin(), unique.end());
    unique.erase(std::unique(unique.begin(), unique.end()), unique.end());
    std::vector<std::int64_t> first(n + 1, 0);   // first unique pair of each low node
    for (std::int64_t pair : unique) ++first[pair / n + 1];
    for (int c = 0; c < n; ++c) first[c + 1] += first[c];
    const std::int64_t w = w_, N = static_cast<std::int64_t>(n) * w;
    std::int64_t nnz = 0;
    for (int c = 0; c < n; ++c) nnz += w * (w + 1) / 2 + (first[c + 1] - first[c]) * w * w;
    if (nnz > INT_MAX || N > INT_MAX)
      throw std::length_error("the level's system is too large for 32-bit sparse indices");
    A_ = SparseMatrix(static_cast<int>(N), static_cast<int>(N));
    A_.resizeNonZeros(static_cast<Index>(nnz));
    int* outer = A_.outerIndexPtr();
    int* inner = A_.innerIndexPtr();
    diagonal_.resize(N);
    std::int64_t pos = 0;
    for (int c = 0; c < n; ++c)
      for (std::int64_t a = 0; a < w; ++a) {
        const std::int64_t col = c * w + a;
        outer[col] = static_cast<int>(pos);
        diagonal_[col] = static_cast<int>(pos);
        for (std::int64_t b = a; b < w; ++b) inner[pos++] = static_cast<int>(c * w + b);
        for (std::int64_t q = first[c]; q < first[c + 1]; ++q)
          for (std::int64_t b = 0; b < w; ++b) inner[pos++] = static_cast<int>((unique[q] % n) * w + b);
      }
    outer[N] = static_cast<int>(pos);
    values_.assign(nnz, 0.0);
    edge_offset_.resize(m);
    for (std::size_t k = 0; k < m; ++k) {
      const auto q = std::lower_bound(unique.begin(), unique.end(), pairs[k]) - unique.begin();
      edge_offset_[k] = static_cast<int>((q - first[pairs[k] / n]) * w);
    }
  }
};

}  // namespace shonan
