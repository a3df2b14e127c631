// Rigorous a-posteriori bounds on the residual E = A - L D L^T of a symmetric factorization,
// evaluated in compensated arithmetic (error-free transformations: TwoSum, and TwoProduct by
// an FMA or Dekker's product; Ogita, Rump and Oishi, "Accurate sum and dot product", SIAM J.
// Sci. Comput. 2005), so that the bound is the actual rounding error of the factorization
// plus a second-order term, never a worst-case estimate. It needs only the computed factor,
// so any factorization (LDL^T with D > 0, or Cholesky L L^T with D = 1) can use it.
// docs/certification.md has the proof and how the certificate uses it.
#pragma once
#include <Eigen/Sparse>
#include <algorithm>
#include <atomic>
#include <cfenv>
#include <cfloat>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "interrupt.hpp"
#include "parallel.hpp"
#include "types.hpp"

namespace shonan {

static_assert(std::numeric_limits<double>::is_iec559, "margin.hpp needs IEEE 754 doubles");
static_assert(FLT_EVAL_METHOD == 0, "margin.hpp needs doubles without extended precision");

struct ResidualBound {
  double abs_sum = 0.0;  // >= sum_ab |E_ab| over the whole symmetric matrix
  double norm1 = 0.0;    // >= max_b sum_a |E_ab| = ||E||_1 = ||E||_inf >= ||E||_2
};

// s + t = a + b exactly (Knuth's TwoSum; exact also under gradual underflow).
inline void two_sum(double a, double b, double& s, double& t) {
  s = a + b;
  const double z = s - a;
  t = (a - (s - z)) + (b - z);
}

// p + e = a * b exactly unless a * b is below 2^-969 in magnitude (then |error| <= 2^-1075)
// or |a|, |b| exceed 2^995 (then the result is not finite). With a hardware FMA, e is one
// fused multiply-add; otherwise Dekker's product with Veltkamp's splitting (a libm fma call
// per product would triple the cost of residual_bound). CMakeLists.txt turns off
// floating-point contraction, which could otherwise fuse these operations.
inline void two_product(double a, double b, double& p, double& e) {
  p = a * b;
#ifdef FP_FAST_FMA
  e = std::fma(a, b, -p);
#else
  constexpr double kSplit = 134217729.0;   // 2^27 + 1
  const double ca = kSplit * a, cb = kSplit * b;
  const double ah = ca - (ca - a), al = a - ah;
  const double bh = cb - (cb - b), bl = b - bh;
  e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
#endif
}

namespace detail {

constexpr double kUnit = std::numeric_limits<double>::epsilon() / 2;
constexpr double kTiny = std::numeric_limits<double>::denorm_min();   // 2^-1074

// An upper bound on x >= 0, the float sum of at most `count` nonnegative terms each carrying
// at most one more rounding: the exact value is <= x / (1 - gamma_{count+1}) <= the result.
inline double inflate(double x, double count) {
  const double g = (count + 2) * kUnit;
  if (!(g < 0.01)) return std::numeric_limits<double>::infinity();
  return x * (1 + 2 * g);
}

inline void require(bool condition, const char* message) {
  if (!condition) throw std::invalid_argument(message);
}

}  // namespace detail

namespace detail {

// The factor and A in raw CSC form, with the row structure of L and the second-order scale.
struct Factor {
  int n = 0, nnz = 0;
  const int *Lp, *Li, *Ap, *Ai;
  const double *Lx, *Ax, *D;
  bool unit;
  std::vector<int> row_start, row_pos, row_col;  // row j of L: positions q (column k) of L_jk
  std::vector<double> whi, wlo;                  // D_k L_jk = whi + wlo exactly, per entry
  double abs_terms = 0.0;  // sum_ab (|A_ab| + sum_k |L_ak| D_k |L_bk|) = sum|A| + sum D s^2
  double max_L = 1.0;
  int max_terms = 1;       // K: the most products in one entry of L D L^T
};

// Columns [begin, end) of one pass over the factor: the products of column j's entries,
// accumulated as hi + lo (Compensated: TwoProduct, TwoSum, every error gathered into lo) or
// in plain double (lo = 0), each entry's |hi + lo| added to `total` (twice off the diagonal),
// to column_sum[j] and, off the diagonal, column_sum[i]; `products` counts the products.
// H and Lo are zero on entry and exit; mark holds no index in [begin, end). Stops early
// (its sums then meaningless) once `halt` is set.
template <bool Compensated>
void accumulate_columns(const Factor& f, int begin, int end, double* __restrict H,
                        double* __restrict Lo, int* __restrict mark, int* __restrict rows,
                        double* __restrict column_sum, double& total, double& products,
                        const std::atomic<bool>& halt) {
  for (int j = begin; j < end && !halt.load(std::memory_order_relaxed); ++j) {
    const double before = products;
    int count = 0;   // rows touched in column j: any pattern works, closed or not
    auto touch = [&](int i) {
      if (mark[i] != j) { mark[i] = j; rows[count++] = i; }
    };
    for (int q = f.Ap[j]; q < f.Ap[j + 1]; ++q) {
      const int i = f.Ai[q];
      if (i < j) continue;
      touch(i);
      double t;
      two_sum(H[i], f.Ax[q], H[i], t);   // exact: H[i] = 0 unless A repeats an entry
      Lo[i] += t;
    }
    // Subtracts x_t (wh + wl) from the entries of rows Li[t], t in [first, last).
    auto subtract = [&](int first, int last, double wh, double wl) {
      for (int t = first; t < last; ++t) {
        const int i = f.Li[t];
        const double x = f.Lx[t];
        touch(i);
        if constexpr (Compensated) {
          double p, e, sum, err;
          two_product(x, wh, p, e);
          two_sum(H[i], -p, sum, err);
          H[i] = sum;
          Lo[i] += (err - e) - x * wl;
        } else {
          H[i] -= x * wh;
        }
      }
      products += last - first;
    };
    for (int r = f.row_start[j]; r < f.row_start[j + 1]; ++r) {   // k < j (or k = j, stored)
      const int q = f.row_pos[r];                                 // L_jk at q, column k
      subtract(q, f.Lp[f.row_col[r] + 1], f.whi[q], f.wlo[q]);    // rows i >= j of column k
    }
    if (f.unit) {                                                 // k = j: L_jj = 1, W = D_j
      touch(j);
      double sum, err;
      two_sum(H[j], -f.D[j], sum, err);
      H[j] = sum;
      Lo[j] += err;
      products += 1;
      subtract(f.Lp[j], f.Lp[j + 1], f.D[j], 0.0);
    }
    for (int c = 0; c < count; ++c) {
      const int i = rows[c];
      const double value = std::abs(H[i] + Lo[i]);   // one rounding: inflate() covers it
      total += (i == j ? 1.0 : 2.0) * value;
      column_sum[j] += value;
      if (i != j) column_sum[i] += value;
      H[i] = Lo[i] = 0.0;
    }
    interrupt::poll(count + (products - before));   // Ctrl-C, the deadline (cpp/interrupt.hpp)
  }
}

// Products of a pass below which it runs on one thread.
inline constexpr double kParallelProducts = 1 << 22;

// The whole pass (accumulate_columns over every column), on thread_count() threads where it
// is large: the columns are cut into chunks of about equal products, chunk c taken by thread
// slot c mod T, each slot with its own scratch and column sums; the sums are combined in
// chunk and slot order, so a given thread count gives the same result on every run.
// Returns (sum_ab |hi_ab + lo_ab|, max_b sum_a |hi_ab + lo_ab|, number of products).
template <bool Compensated>
void accumulate(const Factor& f, double& total, double& max_column, double& products) {
  const int n = f.n;
  std::vector<double> work(static_cast<std::size_t>(n) + 1, 0.0);   // products before column j
  for (int j = 0; j < n; ++j) {
    double w = 1.0 + (f.unit ? 1.0 + f.Lp[j + 1] - f.Lp[j] : 0.0);
    for (int r = f.row_start[j]; r < f.row_start[j + 1]; ++r)
      w += f.Lp[f.row_col[r] + 1] - f.row_pos[r];
    work[j + 1] = work[j] + w;
  }
  const int threads = work[n] < kParallelProducts ? 1 : std::max(1, thread_count());
  const int chunks = threads == 1 ? 1 : 8 * threads;
  std::vector<int> first(static_cast<std::size_t>(chunks) + 1, n);
  first[0] = 0;
  for (int c = 1; c < chunks; ++c)
    first[c] = static_cast<int>(std::lower_bound(work.begin(), work.end(), work[n] * c / chunks) -
                                work.begin());
  std::vector<double> chunk_total(chunks, 0.0), chunk_products(chunks, 0.0);
  std::vector<std::vector<double>> column_sums(threads);
  std::atomic<bool> halt{false};
  parallel_for(threads, threads, [&](int t) {
    std::vector<double> hi(n, 0.0), lo(n, 0.0);
    std::vector<int> stamp(n, -1), touched(n);
    std::vector<double>& column_sum = column_sums[t];
    column_sum.assign(n, 0.0);
    for (int c = t; c < chunks && !halt.load(std::memory_order_relaxed); c += threads) {
      try {
        accumulate_columns<Compensated>(f, first[c], first[c + 1], hi.data(), lo.data(),
                                        stamp.data(), touched.data(), column_sum.data(),
                                        chunk_total[c], chunk_products[c], halt);
      } catch (...) {   // Ctrl-C or the deadline on the calling thread: the others stop too
        halt = true;
        throw;
      }
    }
  });
  total = products = 0.0;
  for (int c = 0; c < chunks; ++c) {
    total += chunk_total[c];
    products += chunk_products[c];
  }
  std::vector<double>& column_sum = column_sums[0];
  for (int t = 1; t < threads; ++t)
    for (int i = 0; i < n; ++i) column_sum[i] += column_sums[t][i];
  max_column = 0.0;
  for (double c : column_sum) max_column = std::max(max_column, c);
}

}  // namespace detail

// Bounds on E = A - L D L^T for A symmetric given by its lower triangle (CSC; entries above
// the diagonal are ignored), L lower triangular CSC with row indices sorted in each column,
// and D the diagonal. With unit_diagonal, L stores only entries strictly below the diagonal
// and its diagonal is 1 (Eigen's SimplicialLDLT); otherwise each column starts with its
// diagonal entry (Cholesky: pass D = 1). Non-finite intermediate values give +inf bounds.
//
// The residual is evaluated in compensated arithmetic, so the bound exceeds the exact
// sum |E_ab| only by a second-order term 2 (K + 3)^2 u^2 sum (|A| + |L| D |L^T|). When even
// a plain double evaluation, whose rounding adds at most gamma_{K+3} sum (|A| + |L| D |L^T|),
// would stay below `budget`, that cheaper evaluation is used (budget = 0: always compensated).
inline ResidualBound residual_bound(const SparseMatrix& A, const SparseMatrix& L, const Vector& D,
                                    bool unit_diagonal, double budget = 0.0) {
  using detail::inflate;
  using detail::kUnit;
  using detail::require;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  detail::Factor f;
  const int n = f.n = static_cast<int>(L.rows());
  require(L.cols() == n && A.rows() == n && A.cols() == n && D.size() == n,
          "residual_bound: A, L and D must have the same size");
  require(A.isCompressed() && L.isCompressed(), "residual_bound: A and L must be compressed");
  require(std::fegetround() == FE_TONEAREST, "residual_bound: needs round-to-nearest");
  f.Lp = L.outerIndexPtr(); f.Li = L.innerIndexPtr(); f.Lx = L.valuePtr();
  f.Ap = A.outerIndexPtr(); f.Ai = A.innerIndexPtr(); f.Ax = A.valuePtr();
  f.D = D.data();
  f.unit = unit_diagonal;
  f.nnz = f.Lp[n];

  // Rows of L, checking its structure.
  f.row_start.assign(n + 1, 0);
  f.row_pos.resize(f.nnz);
  f.row_col.resize(f.nnz);
  for (int k = 0; k < n; ++k) {
    for (int q = f.Lp[k]; q < f.Lp[k + 1]; ++q) {
      const int i = f.Li[q];
      require(i >= k && i < n && (q == f.Lp[k] || f.Li[q - 1] < i),
              "residual_bound: L must be lower triangular with sorted rows");
      require(unit_diagonal ? i > k : (q > f.Lp[k] || i == k),
              unit_diagonal ? "residual_bound: L must not store its unit diagonal"
                            : "residual_bound: each column of L must start with its diagonal");
      ++f.row_start[i + 1];
    }
  }
  for (int i = 0; i < n; ++i) f.row_start[i + 1] += f.row_start[i];
  std::vector<int> fill(f.row_start.begin(), f.row_start.end() - 1);
  for (int k = 0; k < n; ++k)
    for (int q = f.Lp[k]; q < f.Lp[k + 1]; ++q) {
      f.row_col[fill[f.Li[q]]] = k;
      f.row_pos[fill[f.Li[q]]++] = q;
    }
  for (int j = 0; j < n; ++j)
    f.max_terms = std::max(f.max_terms, f.row_start[j + 1] - f.row_start[j] + (f.unit ? 1 : 0));

  // W = D_k L_jk = whi + wlo, and sum_ab sum_k |L_ak| D_k |L_bk| = sum_k D_k s_k^2 with s_k
  // the absolute column sums of L (diagonal included).
  f.whi.resize(f.nnz);
  f.wlo.resize(f.nnz);
  f.max_L = unit_diagonal ? 1.0 : 0.0;
  for (int k = 0; k < n; ++k) {
    double s = unit_diagonal ? 1.0 : 0.0;
    for (int q = f.Lp[k]; q < f.Lp[k + 1]; ++q) {
      two_product(D(k), f.Lx[q], f.whi[q], f.wlo[q]);
      s += std::abs(f.Lx[q]);
      f.max_L = std::max(f.max_L, std::abs(f.Lx[q]));
    }
    f.abs_terms += std::abs(D(k)) * s * s;
  }
  for (int j = 0; j < n; ++j)
    for (int q = f.Ap[j]; q < f.Ap[j + 1]; ++q) {
      const int i = f.Ai[q];
      require(i >= 0 && i < n, "residual_bound: row index of A out of range");
      if (i >= j) f.abs_terms += (i == j ? 1.0 : 2.0) * std::abs(f.Ax[q]);
    }

  // |E_ij| <= |hi + lo| + c (|A_ij| + sum_k |L_ik| D_k |L_jk|) + underflow, with
  // c = 2 (K + 3)^2 u^2 (compensated) or gamma_{K+3} (plain) (docs/certification.md).
  const double K3 = f.max_terms + 3.0;
  if (!(K3 * kUnit < 0.01)) return {kInf, kInf};
  const double entries = static_cast<double>(A.nonZeros()) + 2.0 * f.nnz + 3.0 * n + 3.0;
  const double abs_terms = inflate(f.abs_terms, entries);
  const double plain = inflate(1.02 * K3 * kUnit * abs_terms, 4);
  const double compensated = inflate(2 * K3 * K3 * kUnit * kUnit * abs_terms, 4);
  auto finish = [&](bool is_compensated) {
    double total, max_column, products;
    if (is_compensated) detail::accumulate<true>(f, total, max_column, products);
    else detail::accumulate<false>(f, total, max_column, products);
    const double second = is_compensated ? compensated : plain;
    const double underflow = (products * (2.0 + f.max_L)) * (4 * detail::kTiny);
    ResidualBound bound{inflate(inflate(total, entries) + second + underflow, 3),
                        inflate(inflate(max_column, entries) + second + underflow, 3)};
    if (!std::isfinite(bound.abs_sum) || !std::isfinite(bound.norm1) ||
        !std::isfinite(abs_terms))
      bound.abs_sum = bound.norm1 = kInf;
    return bound;
  };
  if (2 * plain <= budget) {        // the plain residual is about gamma |L| D |L^T| too
    const ResidualBound cheap = finish(false);
    if (cheap.abs_sum <= budget) return cheap;
  }
  return finish(true);
}

// A-priori bounds for a Cholesky factor L (n x n lower triangular) that was computed in
// floating point from A, by any order of its inner products (blocked, multifrontal, with or
// without FMA): P A P^T + E = L L^T with, entrywise, |E_ab| <= gamma_{t_ab+1} (|L| |L^T|)_ab,
// t_ab the number of columns k where both L_ak and L_bk are stored (Higham, Accuracy and
// Stability of Numerical Algorithms, Thm 10.3: each entry is one inner product of that
// length, whatever the order of its sum; stored zeros add nothing). With r_a the entries of
// row a of L, t_ab <= min(r_a, r_b) gives gamma_{t_ab+1} <= g_a g_b, g_a = gamma_{r_a+1}^(1/2).
// For weights w >= 0 on L's rows (w = 1 when `weight` is null):
//   sum_ab w_a w_b |E_ab| <= sum_k c_k^2,  c_k = sum_a |L_ak| w_a g_a,
//   ||E||_1 <= max_b g_b sum_k |L_bk| c_k  (unweighted only),
// three passes over L, no residual evaluated. Valid only for the matrix L was computed from.
// L is read through entries(k, f), which calls f(row, value) for each stored entry of column
// k (row >= k): the supernodal factor's panels in place (cpp/cholesky.hpp), or a CSC matrix
// (the overload below). Every float operation is rounded up, or its sum inflated by its
// length.
template <class Entries>
ResidualBound cholesky_backward_bound(int n, Entries&& entries, const double* weight = nullptr) {
  using detail::inflate;
  using detail::kUnit;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const auto up = [](double x) { return std::nextafter(x, kInf); };
  std::vector<double> g(static_cast<std::size_t>(n), 0.0);      // r_a, then w_a g_a
  int max_column = 1, K = 1;
  for (int k = 0; k < n; ++k) {
    int count = 0;
    entries(k, [&](int row, double) {
      detail::require(row >= k && row < n, "cholesky_backward_bound: L must be lower triangular");
      g[static_cast<std::size_t>(row)] += 1.0;
      ++count;
    });
    max_column = std::max(max_column, count);
  }
  for (int a = 0; a < n; ++a) {
    const double k1 = g[a] + 1.0;
    K = std::max(K, static_cast<int>(g[a]));
    if (!(k1 * kUnit < 0.01)) return {kInf, kInf};
    const double gamma = up(k1 * kUnit / (1 - k1 * kUnit) * (1 + 4 * kUnit));  // >= gamma_{r_a+1}
    const double w = weight ? weight[a] : 1.0;
    if (!(w >= 0) || !std::isfinite(w))
      throw std::invalid_argument("cholesky_backward_bound: weights must be finite and >= 0");
    g[a] = up(up(std::sqrt(gamma) * (1 + 2 * kUnit)) * w * (1 + 2 * kUnit));
  }
  std::vector<double> weighted(static_cast<std::size_t>(n), 0.0);
  double squares = 0.0;
  for (int k = 0; k < n; ++k) {
    double c = 0.0;
    entries(k, [&](int row, double value) { c += std::abs(value) * g[row]; });
    squares += c * c;
    entries(k, [&](int row, double value) { weighted[row] += std::abs(value) * c; });
  }
  double norm = 0.0;
  for (int b = 0; b < n; ++b) norm = std::max(norm, g[b] * weighted[b]);
  // a column sum (<= max_column products), its square and the sum of n squares; a row sum
  // (<= K products of a column sum) and its product with g_b
  // (weighted: the 1-norm is not bounded, +inf)
  const double abs_sum = inflate(squares, 2.0 * max_column + n + 4);
  const double norm1 = weight ? kInf : inflate(norm, 2.0 * max_column + K + 4);
  if (!std::isfinite(abs_sum) || !(norm1 >= 0)) return {kInf, kInf};
  return {abs_sum, norm1};
}

inline ResidualBound cholesky_backward_bound(const SparseMatrix& L) {
  const int n = static_cast<int>(L.cols());
  detail::require(L.isCompressed() && L.rows() == n, "cholesky_backward_bound: L must be square");
  const int* Lp = L.outerIndexPtr();
  const int* Li = L.innerIndexPtr();
  const double* Lx = L.valuePtr();
  return cholesky_backward_bound(n, [&](int k, auto&& g) {
    for (int q = Lp[k]; q < Lp[k + 1]; ++q) g(Li[q], Lx[q]);
  });
}

// sum_i x_i y_i z_i in twice the working precision, with a rigorous bound on its error:
// |sum - value| <= error. Each product is first expanded exactly into four floats by
// TwoProduct (x_i y_i = h + l, h z_i = p1 + e1, l z_i = p2 + e2), and their sum is Ogita,
// Rump and Oishi's Sum2 (a TwoSum cascade whose errors are summed once more).
struct AccurateSum {
  double value = 0.0;
  double error = 0.0;
};

inline AccurateSum accurate_sum_of_products(const double* x, const double* y, const double* z,
                                            long n) {
  double pi = 0.0, sigma = 0.0, absolute = 0.0, absolute_z = 0.0;
  auto add = [&](double term) {
    double q;
    two_sum(pi, term, pi, q);
    sigma += q;
    absolute += std::abs(term);
  };
  for (long i = 0; i < n; ++i) {
    double h, l, p1, e1, p2, e2;
    two_product(x[i], y[i], h, l);
    two_product(h, z[i], p1, e1);
    two_product(l, z[i], p2, e2);
    absolute_z += std::abs(z[i]);
    add(p1);
    add(e1);
    add(p2);
    add(e2);
  }
  const double value = pi + sigma;
  // Sum2 (ORO 2005, Prop. 4.5): |value - s| <= u |s| + gamma_{N-1}^2 sum |terms| for the N = 4n
  // terms; a factor 2 covers 1 / (1 - u) and this bound's own rounding. Products below 2^-969
  // in magnitude are not expanded exactly: off by at most 2^-1075 each, and the error of h
  // and l is multiplied by z_i, hence the last term.
  const double g = 4.0 * n * detail::kUnit;
  const double second = g * g * detail::inflate(absolute, 4.0 * n);
  double error = 2 * (detail::kUnit * std::abs(value) + second) +
                 (absolute_z + 2.0 * n) * (4 * detail::kTiny);
  if (!(g < 0.01) || !std::isfinite(value) || !std::isfinite(error))
    error = std::numeric_limits<double>::infinity();
  return {value, error};
}

}  // namespace shonan
