// Supernodal sparse Cholesky P A P^T = L L^T of a symmetric positive definite matrix whose
// pattern is a graph of n nodes with b x b blocks (b = d for the connection Laplacian and the
// certificate, b = p(p-1)/2 for the LM systems). Multifrontal: for each supernode in
// postorder, its frontal matrix is assembled from A and its children's update matrices, then
// factored with Eigen's dense kernels (blocked LLT, TRSM, SYRK).
//
// The fill-reducing ordering is computed once per pattern on the node graph and expanded to
// blocks: Eigen's AMD, or METIS nested dissection where AMD's factor would cost over 2e8 flops
// and METIS predicts the smaller nnz(L); when
// the predicted sparse work exceeds dense work, the whole matrix is one dense front.
//
// Fronts whose work exceeds kParallelWork are factored by tiles on all the threads of
// thread_count() (cpp/parallel.hpp; SHONAN_GTSAM_THREADS), on a grid of fixed tile size: the
// factor is bitwise the same for any thread count. Smaller fronts take Eigen's kernels on the
// calling thread.
//
// A factorization that completes with all pivots positive and finite proves that A + E is
// positive definite for the backward error E bounded by error_bound() (backward_error.hpp);
// otherwise info() is Eigen::NumericalIssue ("not proven positive definite"). Invalid input
// (non-square, non-finite values, entries outside the analysed pattern) throws.
//
// The factor's scalar is a template parameter: SupernodalCholesky (double) is the one every
// proof uses; SingleSupernodalCholesky (float: half the memory and bandwidth, twice the SIMD
// width) factors and solves where no bound is needed (a preconditioner, the spectral start's
// shift-invert), from the same double A and analysis; it has no error bounds.
//
// Ctrl-C and deadlines: the analysis and factorize poll cpp/interrupt.hpp's hook (between
// analysis steps, while AMD or METIS run on a helper thread, after every front and every
// tile of a parallel front); a stop throws out of them and leaves the factor without values.
//
// Interface of Eigen::SimplicialLLT<SparseMatrix, Eigen::Lower>: only the lower triangle of A
// is read; analyzePattern once per pattern, factorize with new values, solve. The symbolic
// part (CholeskyAnalysis) is immutable and shared: SupernodalCholesky(analysis) makes a new
// numeric factor of it without re-ordering, so a failed trial never touches another factor.
#pragma once
#include <Eigen/Dense>
#include <Eigen/OrderingMethods>
#include <Eigen/Sparse>
#include <metis.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <type_traits>
#include <vector>

#include "aligned.hpp"
#include "backward_error.hpp"
#include "interrupt.hpp"
#include "margin.hpp"
#include "parallel.hpp"
#include "types.hpp"

namespace shonan {

enum class CholeskyOrdering { Auto, AMD, METIS, Dense };

namespace cholesky_detail {

// A symmetric node graph without its diagonal, CSC arrays (column j: adj[ptr[j]..ptr[j+1])).
struct Graph {
  int n = 0;
  std::vector<int> ptr, adj;
};

// Symbolic analysis of one node ordering: order[k] = old node at new position k (postordered),
// parent (elimination tree, -1 at roots) and count (off-diagonal nodes of column k of L).
struct Symbolic {
  std::vector<int> order, parent, count;
  double nnz_L = 0.0, flops = 0.0;  // scalar, for blocks of size b
};

inline Graph node_graph(const SparseMatrix& A, int b) {
  const int n = static_cast<int>(A.cols() / b);
  std::vector<int> mark(static_cast<std::size_t>(n), -1);
  std::vector<std::vector<int>> lower(static_cast<std::size_t>(n));
  for (int J = 0; J < n; ++J) {
    if ((J & 1023) == 0) interrupt::poll();
    for (int j = J * b; j < (J + 1) * b; ++j)
      for (SparseMatrix::InnerIterator it(A, j); it; ++it) {
        const int I = static_cast<int>(it.row()) / b;
        if (I > J && mark[I] != J) {
          mark[I] = J;
          lower[J].push_back(I);
        }
      }
  }
  Graph g;
  g.n = n;
  std::vector<int> degree(static_cast<std::size_t>(n), 0);
  for (int J = 0; J < n; ++J)
    for (int I : lower[J]) ++degree[J], ++degree[I];
  g.ptr.assign(static_cast<std::size_t>(n) + 1, 0);
  for (int J = 0; J < n; ++J) g.ptr[J + 1] = g.ptr[J] + degree[J];
  g.adj.resize(static_cast<std::size_t>(g.ptr[n]));
  std::vector<int> next(g.ptr.begin(), g.ptr.end() - 1);
  for (int J = 0; J < n; ++J)
    for (int I : lower[J]) g.adj[next[J]++] = I, g.adj[next[I]++] = J;
  return g;
}

inline std::vector<int> amd_order(const Graph& g) {
  // Eigen's AMD wants the diagonal in the pattern (without it the ordering is far worse).
  std::vector<Eigen::Triplet<double, int>> entries;
  entries.reserve(g.adj.size() + static_cast<std::size_t>(g.n));
  for (int j = 0; j < g.n; ++j) {
    entries.emplace_back(j, j, 1.0);
    for (int e = g.ptr[j]; e < g.ptr[j + 1]; ++e) entries.emplace_back(g.adj[e], j, 1.0);
  }
  SparseMatrix symmetric(g.n, g.n);
  symmetric.setFromTriplets(entries.begin(), entries.end());
  Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> perm;
  Eigen::AMDOrdering<int>()(symmetric, perm);  // perm.indices()[new] = old (no polls inside)
  return std::vector<int>(perm.indices().data(), perm.indices().data() + g.n);
}

inline std::vector<int> metis_order(const Graph& g) {
  std::vector<int> order(static_cast<std::size_t>(g.n));
  if (g.adj.empty()) {  // METIS needs edges; any order of isolated nodes has no fill
    for (int k = 0; k < g.n; ++k) order[k] = k;
    return order;
  }
  idx_t n = g.n, options[METIS_NOPTIONS];
  METIS_SetDefaultOptions(options);
  options[METIS_OPTION_NUMBERING] = 0;
  std::vector<idx_t> ptr(g.ptr.begin(), g.ptr.end()), adj(g.adj.begin(), g.adj.end());
  std::vector<idx_t> perm(static_cast<std::size_t>(n)), iperm(static_cast<std::size_t>(n));
  // One METIS call at a time (a call left running by interruptible_order may still be at work;
  // METIS' random generator may be shared): the same graph always gets the same ordering.
  static std::mutex& metis_mutex = *new std::mutex;  // never destroyed (detached callers)
  std::lock_guard<std::mutex> lock(metis_mutex);
  if (METIS_NodeND(&n, ptr.data(), adj.data(), nullptr, options, perm.data(), iperm.data()) !=
      METIS_OK)  // no polls inside
    throw std::runtime_error("METIS_NodeND failed");
  for (int k = 0; k < g.n; ++k) order[k] = static_cast<int>(perm[k]);  // perm[new] = old
  return order;
}

// order(g) (amd_order or metis_order, which cannot poll) on a helper thread while this thread
// polls its interrupt hook (cpp/interrupt.hpp) every few ms, so that Ctrl-C acts within
// milliseconds even inside METIS; on a stop the helper is detached and finishes on its own
// copy of g, its result discarded. Without a hook (or a thread) order(g) runs here. The
// ordering is the same either way.
inline std::vector<int> interruptible_order(const Graph& g, std::vector<int> (*order)(const Graph&)) {
  if (!interrupt::current_hook) return order(g);
  struct State {
    std::mutex mutex;
    std::condition_variable finished;
    bool done = false;
    std::vector<int> result;
    std::exception_ptr error;
    Graph graph;
  };
  auto state = std::make_shared<State>();
  state->graph = g;
  std::thread helper;
  try {
    helper = std::thread([state, order] {
      std::vector<int> result;
      std::exception_ptr error;
      try {
        result = order(state->graph);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(state->mutex);
      state->result = std::move(result);
      state->error = error;
      state->done = true;
      state->finished.notify_all();
    });
  } catch (const std::system_error&) {
    return order(g);
  }
  std::unique_lock<std::mutex> lock(state->mutex);
  while (!state->finished.wait_for(lock, interrupt::kCheckInterval, [&] { return state->done; })) {
    lock.unlock();
    try {
      interrupt::poll();
    } catch (...) {
      helper.detach();
      throw;
    }
    lock.lock();
  }
  lock.unlock();
  helper.join();
  if (state->error) std::rethrow_exception(state->error);
  return std::move(state->result);
}

// Elimination tree, postorder and column counts of the node graph in the given order.
inline Symbolic analyse(const Graph& g, const std::vector<int>& order, int b) {
  const int n = g.n;
  std::vector<int> inverse(static_cast<std::size_t>(n)), parent(n, -1), ancestor(n, -1);
  for (int k = 0; k < n; ++k) inverse[order[k]] = k;
  for (int k = 0; k < n; ++k) {  // Liu's algorithm with path compression
    if ((k & 1023) == 0) interrupt::poll();
    for (int e = g.ptr[order[k]]; e < g.ptr[order[k] + 1]; ++e)
      for (int r = inverse[g.adj[e]]; r < k && r != -1;) {
        const int up = ancestor[r];
        ancestor[r] = k;
        if (up == -1) parent[r] = k;
        r = up == k ? -1 : up;
      }
  }
  // Postorder (children before parents, subtrees contiguous), iterative depth-first.
  std::vector<int> head(n, -1), next(n, -1), post, stack;
  post.reserve(n);
  for (int k = n - 1; k >= 0; --k)
    if (parent[k] != -1) next[k] = head[parent[k]], head[parent[k]] = k;
  for (int root = 0; root < n; ++root) {
    if (parent[root] != -1) continue;
    stack.push_back(root);
    while (!stack.empty()) {
      const int k = stack.back();
      if (head[k] != -1) {
        stack.push_back(head[k]);
        head[k] = next[head[k]];
      } else {
        post.push_back(k);
        stack.pop_back();
      }
    }
  }
  Symbolic s;
  s.order.resize(n);
  s.parent.assign(n, -1);
  s.count.assign(n, 0);
  std::vector<int> rank(n);
  for (int k = 0; k < n; ++k) rank[post[k]] = k;
  for (int k = 0; k < n; ++k) {
    s.order[k] = order[post[k]];
    if (parent[post[k]] != -1) s.parent[k] = rank[parent[post[k]]];
    inverse[s.order[k]] = k;
  }
  // Row subtrees: row k of L has a nonzero in column j for each j on the tree paths from
  // the neighbours i < k of k up to k.
  std::vector<int> mark(n, -1);
  for (int k = 0; k < n; ++k) {
    if ((k & 255) == 0) interrupt::poll();
    for (int e = g.ptr[s.order[k]]; e < g.ptr[s.order[k] + 1]; ++e)
      for (int j = inverse[g.adj[e]]; j < k && mark[j] != k; j = s.parent[j]) {
        mark[j] = k;
        ++s.count[j];
      }
  }
  for (int j = 0; j < n; ++j)
    for (int t = 0; t < b; ++t) {
      const double below = static_cast<double>(b) * s.count[j] + (b - 1 - t);
      s.nnz_L += below + 1;
      s.flops += (below + 1) * (below + 1);
    }
  return s;
}

// The largest block size b <= 16 dividing N whose b x b blocks of the lower triangle are on
// average at least 3/4 full (explicit zeros inside blocks cost work, never correctness).
inline int detect_block(const SparseMatrix& A) {
  const int N = static_cast<int>(A.cols());
  for (int b = std::min(16, N); b > 1; --b) {
    if (N % b) continue;
    std::vector<int> mark(static_cast<std::size_t>(N / b), -1);
    double blocks = 0.0, entries = 0.0;
    for (int J = 0; J < N / b; ++J) {
      if ((J & 1023) == 0) interrupt::poll();
      for (int j = J * b; j < (J + 1) * b; ++j)
        for (SparseMatrix::InnerIterator it(A, j); it; ++it) {
          const int I = static_cast<int>(it.row()) / b;
          if (it.row() < j) continue;
          entries += 1;
          if (mark[I] != J) {
            mark[I] = J;
            blocks += I == J ? b * (b + 1) / 2.0 : static_cast<double>(b) * b;
          }
        }
    }
    if (entries >= 0.75 * blocks) return b;
  }
  return 1;
}

// Dense kernels of a large front on a fixed grid of kTile x kTile tiles: each tile of the
// output is written by one task, with the same Eigen calls on the same operands whatever the
// number of threads, and tasks of one step write disjoint tiles, so the result is bitwise
// independent of the thread count (and of the schedule).
//
// The tiled factorization is Cholesky in another order of the same operations: every entry
// l_ij is still a_ij minus the sum of the products l_ik l_jk (k < j), accumulated in some
// order, then divided by l_jj (or square-rooted, i = j). Demmel's componentwise bound
// |E| <= gamma_{k+1} |L| |L|^T holds for any order of evaluation of these inner products,
// blocked variants included (Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed.,
// Thm 10.3: its proof bounds each entry by Lemma 8.4, which holds for any order), so
// backward_error.hpp's and margin.hpp's bounds cover this path as they cover Eigen's
// (itself blocked) LLT.
constexpr int kTile = 256;
// Multiply-adds of a front (nc^3 / 3 + nc^2 nr + nc nr^2, as CholeskyAnalysis::flops counts
// them) above which it is factored by tiles on several threads (about a millisecond of work:
// thread starts cost microseconds).
constexpr double kParallelWork = 2e7;

inline double front_work(double nc, double nr) { return nc * (nc * nc / 3 + nc * nr + nr * nr); }

// S -= P P.topRows(S.cols())^T on the lower trapezoid of S (S.rows() >= S.cols(), P with
// S.rows() rows): per column tile of width kTile, its diagonal tile by a symmetric rank
// update (lower part) and the kTile-row tiles below it by products.
template <typename Scalar>
using Dense = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

template <typename Scalar>
void lower_update(Eigen::Ref<Dense<Scalar>> S, const Eigen::Ref<const Dense<Scalar>>& P, int threads) {
  const int m = static_cast<int>(S.rows()), n = static_cast<int>(S.cols());
  std::vector<std::array<int, 3>> tiles;  // first row, first column, width
  for (int k = 0; k < n; k += kTile) {
    const int kb = std::min(kTile, n - k);
    for (int i = k; i < m; i += i == k ? kb : kTile) tiles.push_back({i, k, kb});
  }
  parallel_for(static_cast<int>(tiles.size()), threads, [&](int t) {
    const auto [i, k, kb] = tiles[static_cast<std::size_t>(t)];
    const auto Pk = P.middleRows(k, kb);
    if (i == k) {
      S.block(k, k, kb, kb).template selfadjointView<Eigen::Lower>().rankUpdate(Pk, Scalar(-1));
    } else {
      const int ib = std::min(kTile, m - i);
      S.block(i, k, ib, kb).noalias() -= P.middleRows(i, ib) * Pk.transpose();
    }
  });
}

// X <- X L^-T (L lower triangular) by kTile-row tiles of X.
template <typename Scalar>
void solve_right_transposed(const Eigen::Ref<const Dense<Scalar>>& L, Eigen::Ref<Dense<Scalar>> X,
                            int threads) {
  const int m = static_cast<int>(X.rows());
  parallel_for((m + kTile - 1) / kTile, threads, [&](int t) {
    const int i = t * kTile;
    L.template triangularView<Eigen::Lower>().solveInPlace(X.middleRows(i, std::min(kTile, m - i)).transpose());
  });
}

// Right-looking tiled Cholesky of the front: panel = [A11; A21] ((nc + nr) x nc) becomes
// [L11; L21] with L11 L11^T = A11, L21 = A21 L11^-T, and U -= L21 L21^T (lower part). Per
// column tile: its diagonal tile by Eigen's LLT on the calling thread (false, the panel left
// partly factored, at a non-positive or non-finite pivot), the rows below it by triangular
// solves, the trailing columns of the panel by lower_update; then U by lower_update.
template <typename Scalar>
bool factor_front(Eigen::Ref<Dense<Scalar>> panel, int nc, Eigen::Ref<Dense<Scalar>> U, int threads) {
  const int m = static_cast<int>(panel.rows());
  for (int j = 0; j < nc; j += kTile) {
    const int jb = std::min(kTile, nc - j), below = j + jb;
    Eigen::Ref<Dense<Scalar>> D = panel.block(j, j, jb, jb);
    Eigen::LLT<Eigen::Ref<Dense<Scalar>>> llt(D);
    if (llt.info() != Eigen::Success || !(D.diagonal().array() > Scalar(0)).all() || !D.diagonal().allFinite())
      return false;
    if (below == m) break;
    solve_right_transposed<Scalar>(D, panel.block(below, j, m - below, jb), threads);
    if (below < nc)
      lower_update<Scalar>(panel.block(below, below, m - below, nc - below),
                           panel.block(below, j, m - below, jb), threads);
  }
  if (m > nc) lower_update<Scalar>(U, panel.bottomRows(m - nc), threads);
  return true;
}

}  // namespace cholesky_detail

// The symbolic part of a factorization: ordering, supernodes, their row structures and the
// predicted memory. Immutable once built, shared (std::shared_ptr) by every numeric factor of
// matrices whose node graph lies within the analysed one, so that refactoring a new matrix
// (another shift, another certificate of the same problem) re-runs no ordering.
struct CholeskyAnalysis {
  using MatrixType = SparseMatrix;
  using Permutation = Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int>;

  int N = 0, block = 1;
  CholeskyOrdering ordering = CholeskyOrdering::Auto;
  Permutation P, Pinv;  // P.indices()[old] = new
  // Supernode s: scalar columns first[s]..first[s+1]-1, rows below rows[row_ptr[s]..],
  // dense column-major panel (columns x (columns + rows below)) at panel_ptr[s] of the values.
  std::vector<int> first{0}, row_ptr{0}, rows, child_ptr{0}, children;
  std::vector<std::size_t> panel_ptr{0};
  std::vector<int> node_order;  // node_order[k] = old node at new position k
  long nnz_L = 0, nnz_A = 0;
  double flops = 0.0;
  // Largest number of doubles held by update matrices at once during factorize (postorder).
  double peak_update = 0.0;

  int supernodes() const { return static_cast<int>(first.size()) - 1; }
  double fill() const { return nnz_A ? static_cast<double>(nnz_L) / nnz_A : 1.0; }
  // Bytes of one numeric factor's panels (kept as long as the factor lives).
  double factor_bytes() const { return 8.0 * static_cast<double>(panel_ptr.back()); }
  // Predicted peak bytes of one factorize: panels, the update matrices alive at once and the
  // permuted copy of A's lower triangle (value and row index per entry, column pointers).
  double factorization_bytes() const {
    return factor_bytes() + 8.0 * peak_update + 12.0 * static_cast<double>(nnz_A) + 4.0 * (N + 1);
  }

  // Ordering, elimination tree, supernodes and their row structures of A's pattern (lower
  // triangle), blocks of size `requested_block` (0: detect) ordered by `requested`.
  static std::shared_ptr<const CholeskyAnalysis> analyse(const MatrixType& A, int requested_block,
                                                         CholeskyOrdering requested);
  // The analysis of A's pattern with blocks of size `block` in the node ordering of `like`,
  // an analysis of the same node graph with any block size (the connection Laplacian's, for
  // a level system of other blocks): no ordering is computed. Any node ordering is valid for
  // any pattern; the shared one is the fill-reducing one where the node graphs agree.
  static std::shared_ptr<const CholeskyAnalysis> analyse_like(const MatrixType& A, int block,
                                                              const CholeskyAnalysis& like);

  // Throws unless A (square, size N) can be factored with this analysis (entries outside the
  // pattern are detected during factorize).
  void check_size(const MatrixType& A) const {
    if (A.rows() != A.cols()) throw std::invalid_argument("Cholesky: A must be square");
    if (A.rows() != N) throw std::invalid_argument("Cholesky: matrix size differs from the analysed pattern");
  }

 private:
  // Predicted sparse flops above this fraction of dense flops N^3/3 choose the dense front.
  static constexpr double kDenseWork = 0.5;
  static constexpr double kMetisWork = 2e8;   // flops of AMD's factor (see analyse)
  // Checks A and its block size, sets N, block and nnz_A.
  void start(const MatrixType& A, int requested_block);
  void build_supernodes(const cholesky_detail::Graph& g, const cholesky_detail::Symbolic& sym);
  static std::vector<int> relaxed(const std::vector<int>& fundamental,
                                  const cholesky_detail::Symbolic& sym);
};

template <typename Scalar_>
class BasicSupernodalCholesky {
 public:
  using MatrixType = CholeskyAnalysis::MatrixType;
  using Scalar = Scalar_;
  using Dense = cholesky_detail::Dense<Scalar>;
  using Buffer = std::vector<Scalar, UninitializedAllocator<Scalar>>;
  using StorageIndex = int;
  using Permutation = CholeskyAnalysis::Permutation;
  using Analysis = std::shared_ptr<const CholeskyAnalysis>;

  BasicSupernodalCholesky() = default;
  explicit BasicSupernodalCholesky(const MatrixType& A) { compute(A); }
  // A factor that reuses an existing analysis (no ordering); factorize() gives it values.
  explicit BasicSupernodalCholesky(Analysis analysis) : analysis_(std::move(analysis)) {
    if (!analysis_) throw std::invalid_argument("Cholesky: no analysis");
  }

  // Block size of the node graph (0: detect) and ordering, used by the next analyzePattern.
  BasicSupernodalCholesky& setBlockSize(int b) {
    if (b < 0) throw std::invalid_argument("Cholesky: block size must be >= 0");
    requested_block_ = b;
    return *this;
  }
  BasicSupernodalCholesky& setOrdering(CholeskyOrdering ordering) {
    requested_ordering_ = ordering;
    return *this;
  }

  BasicSupernodalCholesky& compute(const MatrixType& A) {
    analyzePattern(A);
    factorize(A);
    return *this;
  }

  // A new analysis of A's pattern (other factors sharing the previous one keep it).
  void analyzePattern(const MatrixType& A) {
    analysis_ = CholeskyAnalysis::analyse(A, requested_block_, requested_ordering_);
    values_.clear();
    factored_ = false;
    info_ = Eigen::Success;
  }

  // A new analysis of A's pattern (blocks `block`) in the node ordering of `like`
  // (CholeskyAnalysis::analyse_like).
  void analyzePatternLike(const MatrixType& A, int block, const CholeskyAnalysis& like) {
    analysis_ = CholeskyAnalysis::analyse_like(A, block, like);
    values_.clear();
    factored_ = false;
    info_ = Eigen::Success;
  }

  // Numeric factorization of A, whose pattern must lie within the analysed one.
  void factorize(const MatrixType& A) {
    factored_ = false;
    info_ = Eigen::InvalidInput;
    if (!analysis_) throw std::logic_error("Cholesky: factorize before analyzePattern");
    const CholeskyAnalysis& a = *analysis_;
    a.check_size(A);
    for (Index j = 0; j < A.outerSize(); ++j)
      for (MatrixType::InnerIterator it(A, j); it; ++it)
        if (!std::isfinite(it.value())) throw std::invalid_argument("Cholesky: non-finite entry in A");
    interrupt::poll();
    const int N = a.N;
    MatrixType Ap(N, N);  // lower triangle of P A P^T
    Ap.selfadjointView<Eigen::Lower>() = A.selfadjointView<Eigen::Lower>().twistedBy(a.P);
    values_.resize(a.panel_ptr.back());  // each panel is zeroed before its assembly
    std::vector<int> pos(static_cast<std::size_t>(N)), mark(static_cast<std::size_t>(N), -1);
    std::vector<Buffer> update(a.first.size() - 1);  // pooled storage (cpp/aligned.hpp)
    int threads = 0;  // thread_count(), read at the first large front
    for (std::size_t s = 0; s + 1 < a.first.size(); ++s) {
      const int f = a.first[s], nc = a.first[s + 1] - f, nr = a.row_ptr[s + 1] - a.row_ptr[s];
      const int* rows = a.rows.data() + a.row_ptr[s];
      Eigen::Map<Dense> panel(values_.data() + a.panel_ptr[s], nc + nr, nc);
      // A large front is assembled (by chunks of its columns) and factored on `threads`
      // threads. Only U's lower triangle is ever written or read.
      const bool large = cholesky_detail::front_work(nc, nr) > cholesky_detail::kParallelWork;
      if (large && !threads) threads = thread_count();
      Buffer u_store(static_cast<std::size_t>(nr) * nr);
      Eigen::Map<Dense> U(u_store.data(), nr, nr);
      for (int t = 0; t < nc; ++t) pos[f + t] = t, mark[f + t] = static_cast<int>(s);
      for (int r = 0; r < nr; ++r) pos[rows[r]] = nc + r, mark[rows[r]] = static_cast<int>(s);
      if (large) {
        constexpr int kChunk = 64;
        parallel_for((nc + nr + kChunk - 1) / kChunk, threads, [&](int t) {
          assemble(static_cast<int>(s), Ap, pos, mark, update, panel, U, t * kChunk,
                   std::min(nc + nr, (t + 1) * kChunk));
        });
      } else {
        assemble(static_cast<int>(s), Ap, pos, mark, update, panel, U, 0, nc + nr);
      }
      for (int c = a.child_ptr[s]; c < a.child_ptr[s + 1]; ++c) Buffer().swap(update[a.children[c]]);
      if (large) {
        if (!cholesky_detail::factor_front<Scalar>(panel, nc, U, threads)) return fail();
      } else {
        Eigen::Ref<Dense> L11 = panel.topRows(nc);
        Eigen::LLT<Eigen::Ref<Dense>> llt(L11);
        if (llt.info() != Eigen::Success || !(L11.diagonal().array() > Scalar(0)).all() ||
            !L11.diagonal().allFinite())
          return fail();
        if (nr) {
          auto L21 = panel.bottomRows(nr);
          L11.template triangularView<Eigen::Lower>().solveInPlace(L21.transpose());
          U.template selfadjointView<Eigen::Lower>().rankUpdate(L21, Scalar(-1));
        }
      }
      if (!panel.allFinite()) return fail();
      update[s] = std::move(u_store);
      interrupt::poll(large ? 0.0 : cholesky_detail::front_work(nc, nr) + nc + nr);  // large: polled by tiles
    }
    factored_ = true;
    info_ = Eigen::Success;
    error_bound_ = -1.0;
  }

  Eigen::ComputationInfo info() const { return info_; }

  // x with A x = B (B: N x k), in the factor's precision. A float factor solves for B / 2^e,
  // 2^e near max |B| (exact scalings), so that B's magnitude never under- or overflows float.
  template <typename Rhs>
  Matrix solve(const Eigen::MatrixBase<Rhs>& B) const {
    require_factor();
    const CholeskyAnalysis& a = *analysis_;
    if (B.rows() != a.N) throw std::invalid_argument("Cholesky.solve: wrong number of rows");
    int e = 0;
    if constexpr (!std::is_same_v<Scalar, double>)
      if (B.size()) std::frexp(B.cwiseAbs().maxCoeff(), &e);
    Dense X = (a.P * B.derived().eval() * std::ldexp(1.0, -e)).template cast<Scalar>(), G;
    const int S = a.supernodes();
    for (int s = 0; s < S; ++s) {  // L y = P b
      const auto [f, nc, nr, rows, panel] = supernode(s);
      auto Xs = X.middleRows(f, nc);
      panel.topRows(nc).template triangularView<Eigen::Lower>().solveInPlace(Xs);
      if (!nr) continue;
      G.noalias() = panel.bottomRows(nr) * Xs;
      for (int r = 0; r < nr; ++r) X.row(rows[r]) -= G.row(r);
    }
    for (int s = S - 1; s >= 0; --s) {  // L^T z = y
      const auto [f, nc, nr, rows, panel] = supernode(s);
      auto Xs = X.middleRows(f, nc);
      if (nr) {
        G.resize(nr, X.cols());
        for (int r = 0; r < nr; ++r) G.row(r) = X.row(rows[r]);
        Xs.noalias() -= panel.bottomRows(nr).transpose() * G;
      }
      panel.topRows(nc).template triangularView<Eigen::Lower>().transpose().solveInPlace(Xs);
    }
    return a.P.transpose() * X.template cast<double>() * std::ldexp(1.0, e);
  }

  // The factor L (P A P^T = L L^T) as a scalar lower-triangular CSC matrix.
  MatrixType matrixL() const {
    require_factor();
    const int N = analysis_->N;
    MatrixType L(N, N);
    L.reserve(static_cast<Index>(analysis_->nnz_L));
    for (int s = 0; s < analysis_->supernodes(); ++s) {
      const auto [f, nc, nr, rows, panel] = supernode(s);
      for (int t = 0; t < nc; ++t) {
        L.startVec(f + t);
        for (int i = t; i < nc; ++i) L.insertBack(f + i, f + t) = panel(i, t);
        for (int r = 0; r < nr; ++r) L.insertBack(rows[r], f + t) = panel(nc + r, t);
      }
    }
    L.finalize();
    return L;
  }

  // Bound on ||E||_2 with L L^T = P A P^T + E (demmel_backward_error_bound, D = ones).
  double error_bound() const {
    if (error_bound_ < 0.0)
      error_bound_ = demmel_backward_error_bound(matrixL(), Vector::Ones(analysis_->N));
    return error_bound_;
  }

  // Rigorous bounds on sum_ab |E_ab| and ||E||_1 for the exact residual E = P A P^T - L L^T
  // (lower triangle of A read; cpp/margin.hpp, compensated unless plain double stays below
  // `budget`).
  ResidualBound residual_bound(const MatrixType& A, double budget = 0.0) const {
    require_factor();
    const CholeskyAnalysis& a = *analysis_;
    if (A.rows() != a.N || A.cols() != a.N)
      throw std::invalid_argument("Cholesky.residual_bound: A has the wrong size");
    MatrixType permuted(a.N, a.N);
    permuted.selfadjointView<Eigen::Lower>() = A.selfadjointView<Eigen::Lower>().twistedBy(a.P);
    permuted.makeCompressed();
    return shonan::residual_bound(permuted, matrixL(), Vector::Ones(a.N), false, budget);
  }

  // A-priori bounds on sum_ab |E_ab| and ||E||_1 for E = P A P^T - L L^T, A the matrix this
  // factor was computed from (cholesky_backward_bound, cpp/margin.hpp); with `weight` (one per
  // row of L, i.e. of P A P^T), on sum_ab w_a w_b |E_ab| only.
  ResidualBound backward_bound(const double* weight = nullptr) const {
    require_factor();
    const CholeskyAnalysis& a = *analysis_;
    std::vector<int> super_of(static_cast<std::size_t>(a.N));
    for (int s = 0; s < a.supernodes(); ++s)
      std::fill(super_of.begin() + a.first[s], super_of.begin() + a.first[s + 1], s);
    return cholesky_backward_bound(a.N, [&](int k, auto&& g) {   // matrixL()'s entries, in place
      const auto [f, nc, nr, rows, panel] = supernode(super_of[k]);
      const int t = k - f;
      for (int i = t; i < nc; ++i) g(f + i, panel(i, t));
      for (int r = 0; r < nr; ++r) g(rows[r], panel(nc + r, t));
    }, weight);
  }

  const Analysis& analysis() const { return analysis_; }
  const Permutation& permutationP() const { return analysed().P; }
  const Permutation& permutationPinv() const { return analysed().Pinv; }
  Index rows() const { return analysed().N; }
  Index cols() const { return analysed().N; }
  int block_size() const { return analysed().block; }
  CholeskyOrdering ordering() const { return analysed().ordering; }
  long nnz_L() const { return analysed().nnz_L; }
  long nnz_A() const { return analysed().nnz_A; }
  // nnz(L) / nnz(lower triangle of A).
  double fill() const { return analysed().fill(); }
  int supernodes() const { return analysed().supernodes(); }
  // Predicted multiply-adds of one numeric factorization (sum of squared column counts).
  double flops() const { return analysed().flops; }

 private:
  int requested_block_ = 0;
  CholeskyOrdering requested_ordering_ = CholeskyOrdering::Auto;
  Analysis analysis_;
  std::vector<Scalar, UninitializedAllocator<Scalar>> values_;
  bool factored_ = false;
  Eigen::ComputationInfo info_ = Eigen::InvalidInput;
  mutable double error_bound_ = -1.0;

  const CholeskyAnalysis& analysed() const {
    if (!analysis_) throw std::logic_error("Cholesky: not analysed");
    return *analysis_;
  }
  void fail() { info_ = Eigen::NumericalIssue; }

  struct View {
    int f, nc, nr;
    const int* rows;
    Eigen::Map<const Dense> panel;
  };
  View supernode(int s) const {
    const CholeskyAnalysis& a = *analysis_;
    const int f = a.first[s], nc = a.first[s + 1] - f, nr = a.row_ptr[s + 1] - a.row_ptr[s];
    return {f, nc, nr, a.rows.data() + a.row_ptr[s],
            Eigen::Map<const Dense>(values_.data() + a.panel_ptr[s], nc + nr, nc)};
  }

  void require_factor() const {
    if (!factored_ || info_ != Eigen::Success)
      throw std::runtime_error("Cholesky: no successful factorization");
  }

  // Columns [begin, end) of front s (its panel's, then U's: numbered as pos numbers the
  // front's rows) zeroed (U: its lower triangle), plus A's entries there, plus the children's
  // update columns that land there, children in order: whatever the chunks, every entry is
  // the same sum in the same order.
  void assemble(int s, const MatrixType& Ap, const std::vector<int>& pos, const std::vector<int>& mark,
                const std::vector<Buffer>& update, Eigen::Map<Dense>& panel, Eigen::Map<Dense>& U, int begin,
                int end) const {
    const CholeskyAnalysis& a = *analysis_;
    const int f = a.first[s], nc = a.first[s + 1] - f, nr = a.row_ptr[s + 1] - a.row_ptr[s];
    for (int j = begin; j < end; ++j)
      if (j < nc)
        panel.col(j).setZero();
      else
        U.col(j - nc).tail(nr - (j - nc)).setZero();
    for (int j = begin; j < std::min(end, nc); ++j)
      for (MatrixType::InnerIterator it(Ap, f + j); it; ++it) {
        if (mark[it.row()] != s) throw std::invalid_argument("Cholesky: A has an entry outside the analysed pattern");
        panel(pos[it.row()], j) += static_cast<Scalar>(it.value());
      }
    for (int c = a.child_ptr[s]; c < a.child_ptr[s + 1]; ++c) {
      const int child = a.children[c];
      const int* rows = a.rows.data() + a.row_ptr[child];
      const int m = a.row_ptr[child + 1] - a.row_ptr[child];
      // pos increases along a child's sorted rows: the columns landing in [begin, end) are a range
      const auto lands = [&](int bound) {
        return static_cast<int>(std::partition_point(rows, rows + m, [&](int r) { return pos[r] < bound; }) - rows);
      };
      extend_add(Eigen::Map<const Dense>(update[child].data(), m, m), child, pos, nc, panel, U,
                 lands(begin), lands(end));
    }
  }

  // Adds columns [begin, end) of a child's update matrix (lower triangle, rows = the child's
  // structure) into the parent's front: columns of the supernode into its panel, the rest
  // into U. Distinct child columns go to distinct front columns.
  void extend_add(const Eigen::Map<const Dense>& Uc, int c, const std::vector<int>& pos, int nc,
                  Eigen::Map<Dense>& panel, Eigen::Map<Dense>& U, int begin, int end) const {
    const CholeskyAnalysis& a = *analysis_;
    const int* rows = a.rows.data() + a.row_ptr[c];
    const int m = a.row_ptr[c + 1] - a.row_ptr[c];
    for (int i = begin; i < end; ++i) {
      const int pa = pos[rows[i]];
      if (pa < nc)
        for (int r = i; r < m; ++r) panel(pos[rows[r]], pa) += Uc(r, i);
      else
        for (int r = i; r < m; ++r) U(pos[rows[r]] - nc, pa - nc) += Uc(r, i);
    }
  }
};

// The factor of every proof, and the single-precision one (its error bounds and matrixL are
// never instantiated).
using SupernodalCholesky = BasicSupernodalCholesky<double>;
using SingleSupernodalCholesky = BasicSupernodalCholesky<float>;

inline std::shared_ptr<const CholeskyAnalysis> CholeskyAnalysis::analyse(
    const MatrixType& A, int requested_block, CholeskyOrdering requested) {
  using namespace cholesky_detail;
  auto out = std::make_shared<CholeskyAnalysis>();
  CholeskyAnalysis& a = *out;
  a.start(A, requested_block);
  const Graph g = node_graph(A, a.block);
  const double dense_flops = static_cast<double>(a.N) * a.N * a.N / 3.0;
  Symbolic best;
  a.ordering = CholeskyOrdering::Dense;
  if (requested != CholeskyOrdering::Dense) {
    if (requested != CholeskyOrdering::METIS) {
      best = cholesky_detail::analyse(g, interruptible_order(g, amd_order), a.block);
      a.ordering = CholeskyOrdering::AMD;
    }
    // Auto tries METIS only when AMD's factorization is costly enough for nested
    // dissection's analysis (a few ms per 10^4 nodes) to pay: measured on SLAM-like graphs,
    // AMD wins below ~1e8 flops (SE-Sync's graphs) and METIS cuts fill 25-30 % above.
    if (requested == CholeskyOrdering::METIS ||
        (requested == CholeskyOrdering::Auto && best.flops > kMetisWork)) {
      Symbolic nd = cholesky_detail::analyse(g, interruptible_order(g, metis_order), a.block);
      if (a.ordering != CholeskyOrdering::AMD || nd.nnz_L < best.nnz_L) {
        best = std::move(nd);
        a.ordering = CholeskyOrdering::METIS;
      }
    }
    // Dense kernels run several times faster per flop than small sparse fronts.
    if (requested == CholeskyOrdering::Auto && best.flops > kDenseWork * dense_flops)
      a.ordering = CholeskyOrdering::Dense;
  }
  if (a.ordering == CholeskyOrdering::Dense) {
    best = Symbolic();
    best.order.resize(static_cast<std::size_t>(g.n));
    for (int k = 0; k < g.n; ++k) best.order[k] = k;
    best.flops = dense_flops;
  }
  a.flops = best.flops;
  a.node_order = best.order;
  a.build_supernodes(g, best);
  return out;
}

inline std::shared_ptr<const CholeskyAnalysis> CholeskyAnalysis::analyse_like(
    const MatrixType& A, int block, const CholeskyAnalysis& like) {
  using namespace cholesky_detail;
  if (block < 1) throw std::invalid_argument("Cholesky: block size must be >= 1");
  auto out = std::make_shared<CholeskyAnalysis>();
  CholeskyAnalysis& a = *out;
  a.start(A, block);
  const Graph g = node_graph(A, a.block);
  if (static_cast<std::size_t>(g.n) != like.node_order.size())
    throw std::invalid_argument("Cholesky: the shared ordering is of " +
                                std::to_string(like.node_order.size()) + " nodes, the pattern has " +
                                std::to_string(g.n));
  a.ordering = like.ordering;
  Symbolic best;
  if (a.ordering == CholeskyOrdering::Dense) {
    best.order = like.node_order;
    best.flops = static_cast<double>(a.N) * a.N * a.N / 3.0;
  } else {
    best = cholesky_detail::analyse(g, like.node_order, a.block);
  }
  a.flops = best.flops;
  a.node_order = best.order;
  a.build_supernodes(g, best);
  return out;
}

inline void CholeskyAnalysis::start(const MatrixType& A, int requested_block) {
  using namespace cholesky_detail;
  if (requested_block < 0) throw std::invalid_argument("Cholesky: block size must be >= 0");
  if (A.rows() != A.cols()) throw std::invalid_argument("Cholesky: A must be square");
  if (A.rows() == 0) throw std::invalid_argument("Cholesky: A is empty");
  N = static_cast<int>(A.rows());
  block = requested_block ? requested_block : detect_block(A);
  if (N % block)
    throw std::invalid_argument("Cholesky: block size " + std::to_string(block) +
                                " does not divide the matrix size " + std::to_string(N));
  for (int j = 0; j < N; ++j)
    for (MatrixType::InnerIterator it(A, j); it; ++it) nnz_A += it.row() >= j;
}

// Relaxed amalgamation (as CHOLMOD's): a supernode merges into its parent when the two are
// contiguous and the explicit zeros this adds stay a small fraction of the merged panel
// (any fraction up to 4 nodes, 80% up to 16, 10% up to 48, 5% beyond), trading a few
// zero flops for larger dense kernels. Structures stay those of the parent.
inline std::vector<int> CholeskyAnalysis::relaxed(const std::vector<int>& fundamental,
                                                  const cholesky_detail::Symbolic& sym) {
  const int S = static_cast<int>(fundamental.size()) - 1;
  std::vector<int> first(fundamental.begin(), fundamental.end() - 1), columns(S), below(S);
  std::vector<int> super_of(sym.parent.size()), parent(S, -1);
  std::vector<double> zeros(S, 0.0);
  std::vector<char> merged(S, 0);
  for (int s = 0; s < S; ++s) {
    columns[s] = fundamental[s + 1] - fundamental[s];
    below[s] = sym.count[fundamental[s + 1] - 1];
    for (int j = fundamental[s]; j < fundamental[s + 1]; ++j) super_of[j] = s;
  }
  for (int s = 0; s < S; ++s)
    if (sym.parent[fundamental[s + 1] - 1] != -1) parent[s] = super_of[sym.parent[fundamental[s + 1] - 1]];
  for (int s = 0; s < S; ++s) {
    const int p = parent[s];
    if (p == -1 || first[p] != first[s] + columns[s]) continue;
    const double nc = columns[s] + columns[p];
    const double z = zeros[s] + zeros[p] + columns[s] * double(columns[p] + below[p] - below[s]);
    const double entries = nc * (nc + 1) / 2 + nc * below[p];
    const double allowed = nc <= 4 ? 1.0 : nc <= 16 ? 0.8 : nc <= 48 ? 0.1 : 0.05;
    if (z > allowed * entries) continue;
    merged[s] = 1;
    first[p] = first[s];
    columns[p] += columns[s];
    zeros[p] = z;
  }
  std::vector<int> out;
  for (int s = 0; s < S; ++s)
    if (!merged[s]) out.push_back(first[s]);
  out.push_back(fundamental.back());
  return out;
}

// Fundamental supernodes of the node elimination tree (node j joins j+1 when j+1 is its
// parent and column j of L is column j+1 plus the diagonal), relaxed, their row
// structures, the scalar permutation and the peak memory of the update matrices.
inline void CholeskyAnalysis::build_supernodes(const cholesky_detail::Graph& g,
                                               const cholesky_detail::Symbolic& sym) {
  const int n = g.n, b = block;
  const bool dense = ordering == CholeskyOrdering::Dense;
  Eigen::VectorXi old_of(N);
  for (int k = 0; k < n; ++k)
    for (int t = 0; t < b; ++t) old_of[k * b + t] = sym.order[k] * b + t;
  Pinv.indices() = old_of;
  P = Pinv.inverse();
  std::vector<int> node_first{0}, super_of(static_cast<std::size_t>(n));
  for (int j = 1; j < n && !dense; ++j)
    if (sym.parent[j - 1] != j || sym.count[j - 1] != sym.count[j] + 1) node_first.push_back(j);
  node_first.push_back(n);
  if (!dense) node_first = relaxed(node_first, sym);
  const int S = static_cast<int>(node_first.size()) - 1;
  for (int s = 0; s < S; ++s)
    for (int j = node_first[s]; j < node_first[s + 1]; ++j) super_of[j] = s;
  // Children of each supernode (CSR), in increasing order.
  std::vector<int> super_parent(S, -1), degree(S + 1, 0);
  for (int s = 0; s < S && !dense; ++s) {
    const int p = sym.parent[node_first[s + 1] - 1];
    if (p != -1) super_parent[s] = super_of[p], ++degree[super_of[p] + 1];
  }
  child_ptr.assign(S + 1, 0);
  for (int s = 0; s < S; ++s) child_ptr[s + 1] = child_ptr[s] + degree[s + 1];
  children.resize(child_ptr[S]);
  std::vector<int> next(child_ptr.begin(), child_ptr.end() - 1);
  for (int s = 0; s < S; ++s)
    if (super_parent[s] != -1) children[next[super_parent[s]]++] = s;
  // Node structures below each supernode: its columns' neighbours plus its children's.
  std::vector<int> inverse(static_cast<std::size_t>(n)), mark(static_cast<std::size_t>(n), -1);
  std::vector<int> node_ptr{0}, node_rows;
  for (int k = 0; k < n; ++k) inverse[sym.order[k]] = k;
  for (int s = 0; s < S && !dense; ++s) {
    if ((s & 255) == 0) interrupt::poll();
    const int last = node_first[s + 1] - 1, start = static_cast<int>(node_rows.size());
    auto add = [&](int i) {
      if (i > last && mark[i] != s) mark[i] = s, node_rows.push_back(i);
    };
    for (int j = node_first[s]; j <= last; ++j)
      for (int e = g.ptr[sym.order[j]]; e < g.ptr[sym.order[j] + 1]; ++e) add(inverse[g.adj[e]]);
    for (int c = child_ptr[s]; c < child_ptr[s + 1]; ++c)
      for (int r = node_ptr[children[c]]; r < node_ptr[children[c] + 1]; ++r) add(node_rows[r]);
    std::sort(node_rows.begin() + start, node_rows.end());
    node_ptr.push_back(static_cast<int>(node_rows.size()));
  }
  if (dense) node_ptr.push_back(0);
  // Expand to scalars; the update matrices (nr x nr each) live from their supernode's
  // factorization to their parent's assembly.
  first.assign(S + 1, 0);
  row_ptr.assign(S + 1, 0);
  panel_ptr.assign(S + 1, 0);
  rows.clear();
  rows.reserve(node_rows.size() * b);
  nnz_L = 0;
  double live = 0.0;
  for (int s = 0; s < S; ++s) {
    if ((s & 1023) == 0) interrupt::poll();
    first[s + 1] = node_first[s + 1] * b;
    for (int r = node_ptr[s]; r < node_ptr[s + 1]; ++r)
      for (int t = 0; t < b; ++t) rows.push_back(node_rows[r] * b + t);
    row_ptr[s + 1] = static_cast<int>(rows.size());
    const long nc = first[s + 1] - first[s], nr = row_ptr[s + 1] - row_ptr[s];
    panel_ptr[s + 1] = panel_ptr[s] + static_cast<std::size_t>((nc + nr) * nc);
    nnz_L += nc * (nc + 1) / 2 + nc * nr;
    const double own = static_cast<double>(nr) * nr;
    peak_update = std::max(peak_update, live + own);
    for (int c = child_ptr[s]; c < child_ptr[s + 1]; ++c) {
      const double m = row_ptr[children[c] + 1] - row_ptr[children[c]];
      live -= m * m;
    }
    live += own;
  }
}

}  // namespace shonan
