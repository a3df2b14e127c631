// The level-p problem of the Riemannian staircase, natively (Shonan eq. 44-49): the lifted
// cost, the damped (Gauss-)Newton system of GTSAM's error 0.5 f on the node graph's block
// pattern, its sparse Cholesky factorization (symbolic analysis once, numeric per trial), the
// Cayley retraction of gtsam.SOn, and an optional Karcher-mean prior (Shonan App. B.2) whose
// dense rank-D term is solved by Sherman-Morrison-Woodbury. The assembly loops, PCG and the
// factorization poll cpp/interrupt.hpp's hook (Ctrl-C from the bindings).
#pragma once
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "aligned.hpp"
#include "block_system.hpp"
#include "cholesky.hpp"
#include "interrupt.hpp"
#include "karcher.hpp"
#include "shonan_factor.hpp"
#include "so.hpp"
#include "types.hpp"

namespace shonan {

// Cayley retraction of gtsam.SOn on n row-major p x p blocks: Q_k <- Q_k (I + X)(I - X)^{-1}
// with X = Hat(xi_k / 2), xi_k the k-th D-vector. P is p at compile time (no allocation per
// block: a tenth of the dynamic version's time at p = 2) or Eigen::Dynamic.
template <int P>
void cayley_retract_blocks(const double* Q, const double* xi, double* out, std::size_t n,
                           int p, const std::vector<Generator>& gens) {
  using Block = Eigen::Matrix<double, P, P, Eigen::RowMajor>;
  const std::size_t D = gens.size(), pp = static_cast<std::size_t>(p) * p;
  const Block I = Block::Identity(p, p);
  Block X(p, p);
  for (std::size_t k = 0; k < n; ++k) {
    X.setZero();
    for (std::size_t g = 0; g < D; ++g) {
      X(gens[g].row, gens[g].col) += 0.5 * xi[k * D + g];
      X(gens[g].col, gens[g].row) -= 0.5 * xi[k * D + g];
    }
    Eigen::Map<Block>(out + k * pp, p, p).noalias() =
        Eigen::Map<const Block>(Q + k * pp, p, p) * ((I + X) * (I - X).inverse());
  }
}

inline void cayley_retract_blocks(const double* Q, const double* xi, double* out,
                                  std::size_t n, int p, const std::vector<Generator>& gens) {
  switch (p) {
    case 2: return cayley_retract_blocks<2>(Q, xi, out, n, p, gens);
    case 3: return cayley_retract_blocks<3>(Q, xi, out, n, p, gens);
    case 4: return cayley_retract_blocks<4>(Q, xi, out, n, p, gens);
    case 5: return cayley_retract_blocks<5>(Q, xi, out, n, p, gens);
    default: return cayley_retract_blocks<Eigen::Dynamic>(Q, xi, out, n, p, gens);
  }
}

// Edges (i, j) with measurements R_ij (column-major d x d blocks) and weights kappa.
struct LevelMeasurements {
  int n, d;
  std::vector<int> i, j;
  AlignedDoubles R;            // m blocks, column-major
  std::vector<double> kappa;
  std::size_t m() const { return kappa.size(); }
  ConstMatrixMap rotation(std::size_t k) const {
    return ConstMatrixMap(R.data() + k * d * d, d, d);
  }

  // edges: 2m indices (i_0, j_0, i_1, ...) in 0..n-1, no self-loops; R: m row-major d x d
  // blocks, finite; kappa: m finite positive weights (checked).
  LevelMeasurements(int n_, int d_, const std::int64_t* edges, const double* R_,
                    const double* kappa_, std::size_t m)
      : n(n_), d(d_), i(m), j(m), R(m * d_ * d_), kappa(kappa_, kappa_ + m) {
    for (std::size_t k = 0; k < m; ++k) {
      const std::int64_t a = edges[2 * k], b = edges[2 * k + 1];
      if (a < 0 || a >= n || b < 0 || b >= n)
        throw std::out_of_range("edge " + std::to_string(k) + " has an index outside 0..n-1");
      if (a == b) throw std::invalid_argument("edge " + std::to_string(k) + " is a self-loop");
      if (!std::isfinite(kappa[k]) || kappa[k] <= 0)
        throw std::invalid_argument("weight of edge " + std::to_string(k) +
                                    " must be finite and positive");
      i[k] = static_cast<int>(a);
      j[k] = static_cast<int>(b);
      for (int r = 0; r < d; ++r)
        for (int c = 0; c < d; ++c) {
          const double v = R_[k * d * d + r * d + c];
          if (!std::isfinite(v))
            throw std::invalid_argument("measurement of edge " + std::to_string(k) +
                                        " is not finite");
          R[k * d * d + c * d + r] = v;
        }
    }
  }
};

// Row-major p x p blocks (n of them, finite: checked) in column-major order.
inline AlignedDoubles column_major_blocks(const double* Q, int n, int p) {
  const std::size_t pp = static_cast<std::size_t>(p) * p;
  AlignedDoubles out(static_cast<std::size_t>(n) * pp);
  for (int b = 0; b < n; ++b)
    for (int r = 0; r < p; ++r)
      for (int c = 0; c < p; ++c) {
        const double v = Q[b * pp + r * p + c];
        if (!std::isfinite(v)) throw std::invalid_argument("Q is not finite");
        out[b * pp + c * p + r] = v;
      }
  return out;
}

// The level's sizes, checked before anything is sized by them.
inline void check_level(int n, int p, int d, std::size_t m) {
  if (n < 1) throw std::invalid_argument("the level needs n >= 1 nodes");
  if (d < 1 || d > p || p < 2 || p > 64)
    throw std::invalid_argument("the level needs 1 <= d <= p and 2 <= p <= 64");
  if (m < 1) throw std::invalid_argument("the level needs at least one edge");
}

class LevelSolver {
 public:
  // edges: 2m indices (i_0, j_0, i_1, ...); R: m row-major d x d blocks; kappa: m weights.
  // analysis: the symbolic analysis of the node graph's pattern with D x D blocks to share
  // (the problem's, cpp/cholesky.hpp, when D = d), or null to analyse the pattern here.
  LevelSolver(int n, int p, int d, const std::int64_t* edges, const double* R,
              const double* kappa, std::size_t m,
              SupernodalCholesky::Analysis analysis = nullptr)
      : data_((check_level(n, p, d, m), n), d, edges, R, kappa, m),
        p_(p), D_(so_dim(p)), gens_(so_generators(p)) {
    active_columns(gens_, d, active_, active_count_);
    system_ = BlockSystem(n, data_.i, data_.j, D_, std::move(analysis));
  }

  int n() const { return data_.n; }
  int p() const { return p_; }
  int d() const { return data_.d; }
  int tangent_dim() const { return D_; }

  // Anchors (n row-major p x p rotations) and weight beta of a Karcher-mean prior
  // e(Q) = sum_i c(A_i^T Q_i) with precision beta; beta = 0 removes it.
  void set_prior(const double* anchors, double beta) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!std::isfinite(beta) || beta < 0)
      throw std::invalid_argument("the prior's weight beta must be finite and >= 0");
    anchors_ = beta > 0 ? column_major(anchors) : AlignedDoubles();
    beta_ = beta;
    g_.resize(0);   // the next solve needs a linearization with this prior
  }
  bool has_prior() const { return beta_ > 0; }

  // f(Q) = sum kappa ||Q_j P - Q_i P R_ij||^2 (+ beta ||e(Q)||^2 with a prior): twice
  // GTSAM's error of the level's factors. Q: n row-major p x p blocks.
  double cost(const double* Q) const {
    std::lock_guard<std::mutex> lock(mutex_);
    const AlignedDoubles Qc = column_major(Q);
    const int d = data_.d;
    double total = 0.0;
    Vector e(p_ * d);
    for (std::size_t k = 0; k < data_.m(); ++k) {
      if ((k & 4095) == 0) interrupt::poll();
      shonan_error(block(Qc, data_.i[k]), block(Qc, data_.j[k]), data_.rotation(k), e);
      total += data_.kappa[k] * e.squaredNorm();
    }
    if (has_prior()) total += beta_ * prior_error(Qc, nullptr).squaredNorm();
    return total;
  }

  // Assemble J^T W J (+ B, the exact second-order blocks, when newton) and the gradient
  // g = -J^T W e at Q, of GTSAM's error 0.5 f (Shonan eq. 47-48, factors.second_order_blocks).
  // The columns of J (shonan_jacobians) are vec(Q_j G_k P) and -vec(Q_i G_k P R_ij), and each
  // G_k P has at most two non-zero columns, signed unit vectors (Column): so every entry of
  // H_i^T H_i, H_j^T H_j, H_i^T H_j and J^T e is a sum of at most four entries of the p x p
  // products Q_i^T Q_i, Q_j^T Q_j, Q_i^T Q_j and the p x d products Q^T E (R^T), with
  // E = Q_j P - Q_i P R_ij: no p d x D Jacobian is formed.
  void linearize(const double* Q, bool newton) {
    std::lock_guard<std::mutex> lock(mutex_);
    const AlignedDoubles Qc = column_major(Q);
    const int d = data_.d, n = data_.n;
    system_.clear();
    g_.setZero(static_cast<Index>(n) * D_);
    AlignedDoubles W(newton ? static_cast<std::size_t>(n) * p_ * d : 0, 0.0);
    struct Unfinished {  // a stop (cpp/interrupt.hpp) mid-assembly leaves no linearization
      Vector& g;
      bool done = false;
      ~Unfinished() { if (!done) g.resize(0); }
    } unfinished{g_};
    if (p_ == 2 && d == 2) assemble<2, 2>(Qc, newton, W);
    else if (p_ == 3 && d == 2) assemble<3, 2>(Qc, newton, W);
    else if (p_ == 4 && d == 2) assemble<4, 2>(Qc, newton, W);
    else if (p_ == 3 && d == 3) assemble<3, 3>(Qc, newton, W);
    else if (p_ == 4 && d == 3) assemble<4, 3>(Qc, newton, W);
    else if (p_ == 5 && d == 3) assemble<5, 3>(Qc, newton, W);
    else assemble<Eigen::Dynamic, Eigen::Dynamic>(Qc, newton, W);
    if (newton) add_second_order(W);
    if (has_prior()) linearize_prior(Qc);
    unfinished.done = true;
  }

  // Solve (J^T W J + B + lambda I + beta J_K^T J_K) delta = g at the last linearization:
  // numeric refactorization of the sparse part, Woodbury for the prior's rank-D term.
  // Returns delta (n D, node-major) or nothing when the damped matrix is not positive
  // definite (then LM raises lambda).
  std::optional<Vector> solve(double lambda) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!std::isfinite(lambda) || lambda < 0)
      throw std::invalid_argument("lambda must be finite and >= 0");
    if (g_.size() == 0) throw std::logic_error("LevelSolver.solve before linearize");
    if (!system_.factor(lambda)) return std::nullopt;
    Vector delta;
    if (!has_prior()) {
      delta = system_.factorization().solve(g_);
    } else {   // (H + U U^T)^-1 g = H^-1 g - H^-1 U (I + U^T H^-1 U)^-1 U^T H^-1 g
      Matrix rhs(g_.size(), 1 + D_);
      rhs.col(0) = g_;
      rhs.rightCols(D_) = U_;
      const Matrix solved = system_.factorization().solve(rhs);
      const Matrix HU = solved.rightCols(D_);
      const Matrix capacitance = Matrix::Identity(D_, D_) + U_.transpose() * HU;
      delta = solved.col(0) - HU * capacitance.ldlt().solve(U_.transpose() * solved.col(0));
    }
    if (!delta.allFinite()) return std::nullopt;
    return delta;
  }

  // Preconditioned conjugate gradients on the same damped system (H + lambda I + U U^T)
  // delta = g, from delta = 0, until ||r|| <= rtol ||g|| or max_iterations: the inexact step
  // of levels whose factorization would cost far more than a few hundred products with H
  // (dense random or SfM view graphs: block-Jacobi), or whose H is close to a matrix already
  // factored (`preconditioner`, a factor F of M ~ H / scale: z = scale F^-1 r). Indefinite
  // when a diagonal block is not positive definite (block-Jacobi) or a search direction has
  // p^T A p <= 0 (LM then raises lambda, as for a failed factorization); NotConverged
  // returns the last iterate.
  enum class PcgStatus { Converged, Indefinite, NotConverged };
  struct PcgResult {
    PcgStatus status;
    Vector delta;
    int iterations;
  };
  template <typename Factor = SupernodalCholesky>   // or SingleSupernodalCholesky
  PcgResult solve_pcg(double lambda, double rtol, int max_iterations,
                      const Factor* preconditioner = nullptr, double scale = 1.0) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!std::isfinite(lambda) || lambda < 0)
      throw std::invalid_argument("lambda must be finite and >= 0");
    if (!(rtol > 0) || max_iterations < 1)
      throw std::invalid_argument("PCG needs rtol > 0 and max_iterations >= 1");
    if (g_.size() == 0) throw std::logic_error("LevelSolver.solve_pcg before linearize");
    if (preconditioner) {
      if (preconditioner->rows() != system_.size())
        throw std::invalid_argument("the preconditioner's size " +
                                    std::to_string(preconditioner->rows()) +
                                    " differs from the level's system size " +
                                    std::to_string(system_.size()));
      if (preconditioner->info() != Eigen::Success)
        throw std::invalid_argument("the preconditioner is not a positive definite factor");
      if (!(scale > 0) || !std::isfinite(scale))
        throw std::invalid_argument("the preconditioner's scale must be finite and > 0");
    }
    AlignedDoubles values(system_.values());
    for (int pos : system_.diagonal()) values[pos] += lambda;
    std::vector<Eigen::LLT<Matrix>> blocks(preconditioner ? 0 : static_cast<std::size_t>(data_.n));
    const int* outer = system_.pattern().outerIndexPtr();
    for (int c = 0; c < static_cast<int>(blocks.size()); ++c) {
      Matrix B(D_, D_);
      for (int a = 0; a < D_; ++a)
        for (int b = a; b < D_; ++b) B(b, a) = B(a, b) = values[outer[c * D_ + a] + b - a];
      blocks[c].compute(B);
      if (blocks[c].info() != Eigen::Success) return {PcgStatus::Indefinite, Vector(), 0};
    }
    const auto precondition = [&](const Vector& r) -> Vector {
      if (preconditioner) return scale * preconditioner->solve(r);
      Vector z(r.size());
      for (int c = 0; c < data_.n; ++c) z.segment(c * D_, D_) = blocks[c].solve(r.segment(c * D_, D_));
      return z;
    };
    const double target = rtol * g_.norm();
    Vector x = Vector::Zero(g_.size()), r = g_, z = precondition(r), d = z, Ad;
    double rz = r.dot(z);
    for (int k = 1; k <= max_iterations; ++k) {
      interrupt::poll(4.0 * static_cast<double>(values.size()));
      Ad = system_.symmetric_product(values, d);
      if (has_prior()) Ad.noalias() += U_ * (U_.transpose() * d);
      const double dAd = d.dot(Ad);
      if (!(dAd > 0)) return {PcgStatus::Indefinite, Vector(), k};
      const double alpha = rz / dAd;
      x += alpha * d;
      r -= alpha * Ad;
      if (r.norm() <= target) return {PcgStatus::Converged, x, k};
      z = precondition(r);
      const double rz_next = r.dot(z);
      d = z + (rz_next / rz) * d;
      rz = rz_next;
    }
    return {x.allFinite() ? PcgStatus::NotConverged : PcgStatus::Indefinite, x, max_iterations};
  }

  // Predicted multiply-adds of one factorization of the damped system, and its stored
  // entries (lower triangle): what a PCG iteration costs is a few times the latter.
  double factor_flops() const { return system_.factor_flops(); }
  long system_nonzeros() const { return system_.nonzeros(); }
  // Predicted peak bytes of one solve(): its factorization's (CholeskyAnalysis::
  // factorization_bytes, from the symbolic analysis of this system's pattern) plus, with a
  // prior, Woodbury's dense n D x (1 + D) blocks: the right-hand sides, the factor's solve
  // (its evaluated, permuted and returned copies), the solution and H^-1 U, six in all.
  double solve_bytes() const {
    const double woodbury = has_prior() ? 6.0 * 8.0 * static_cast<double>(system_.size()) * (1 + D_) : 0.0;
    return system_.factor_bytes() + woodbury;
  }

  // The last linearization's (undamped) lower triangle and gradient, for tests.
  SparseMatrix hessian() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return system_.matrix();
  }
  Vector gradient() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return g_;
  }
  Matrix prior_factor() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return U_;
  }

 private:
  LevelMeasurements data_;
  int p_, D_;
  std::vector<Generator> gens_;
  std::vector<std::array<Column, 2>> active_;   // per generator, the non-zero columns of G_k P
  std::vector<int> active_count_;
  BlockSystem system_;              // J^T W J + B at the last linearization, its factor
  Vector g_;
  double beta_ = 0.0;
  AlignedDoubles anchors_;          // column-major p x p blocks
  Matrix U_;                        // sqrt(beta) J_K^T (n D x D) at the last linearization
  mutable std::mutex mutex_;

  AlignedDoubles column_major(const double* Q) const {
    return column_major_blocks(Q, data_.n, p_);
  }

  ConstMatrixMap block(const AlignedDoubles& Qc, int node) const {
    return ConstMatrixMap(Qc.data() + static_cast<std::size_t>(node) * p_ * p_, p_, p_);
  }

  // linearize's pass over the edges with p = P and d = Dd fixed at compile time (the levels
  // met most: fixed-size products, no loop over a runtime size), or Eigen::Dynamic for any.
  template <int P, int Dd>
  void assemble(const AlignedDoubles& Qc, bool newton, AlignedDoubles& W) {
    constexpr int DD = P == Eigen::Dynamic ? Eigen::Dynamic : P * (P - 1) / 2;
    using PxP = Eigen::Matrix<double, P, P>;
    using PxD = Eigen::Matrix<double, P, Dd>;
    using DxD = Eigen::Matrix<double, Dd, Dd>;
    using Tangent = Eigen::Matrix<double, DD, DD>;
    const int d = data_.d, n = data_.n, p = p_;
    const std::size_t pp = static_cast<std::size_t>(p) * p;
    auto node_block = [&](int node) { return Eigen::Map<const PxP>(Qc.data() + node * pp, p, p); };
    std::vector<PxP, Eigen::aligned_allocator<PxP>> gram(n);
    for (int node = 0; node < n; ++node)
      gram[node].noalias() = node_block(node).transpose() * node_block(node);
    PxD E(p, d), Fi(p, d), Fj(p, d), T(p, d);
    PxP cross(p, p);
    DxD M(d, d);
    Tangent Hii(D_, D_), Hjj(D_, D_), Hij(D_, D_);
    Eigen::Matrix<double, DD, 1> gi(D_), gj(D_);
    for (std::size_t k = 0; k < data_.m(); ++k) {
      if ((k & 511) == 0) interrupt::poll();
      const int i = data_.i[k], j = data_.j[k];
      const double w = data_.kappa[k];
      const auto Qi = node_block(i), Qj = node_block(j);
      const Eigen::Map<const DxD> R(data_.R.data() + k * d * d, d, d);
      E.noalias() = Qj.template leftCols<Dd>(d) - Qi.template leftCols<Dd>(d) * R;
      Fj.noalias() = Qj.transpose() * E;
      T.noalias() = Qi.transpose() * E;
      Fi.noalias() = T * R.transpose();
      cross.noalias() = Qi.transpose() * Qj;
      M.noalias() = R * R.transpose();
      rotation_terms(active_, active_count_, w, Fi, Fj, cross, gram[i], gram[j], M, R, gi, gj,
                     Hii, Hjj, Hij);
      for (int a = 0; a < D_; ++a) {
        g_(static_cast<Index>(i) * D_ + a) += w * gi(a);
        g_(static_cast<Index>(j) * D_ + a) -= w * gj(a);
      }
      system_.add_diagonal_block(i, Hii);
      system_.add_diagonal_block(j, Hjj);
      system_.add_edge_block(k, i, j, Hij);
      if (newton) {   // W_j += kappa Q_j^T E, W_i -= kappa Q_i^T E R^T
        Eigen::Map<PxD>(W.data() + static_cast<std::size_t>(j) * p * d, p, d) += w * Fj;
        Eigen::Map<PxD>(W.data() + static_cast<std::size_t>(i) * p * d, p, d) -= w * Fi;
      }
    }
  }

  // B_i[k, l] = 0.5 <[W_i, 0], G_k G_l + G_l G_k> (factors.second_order_blocks).
  void add_second_order(const AlignedDoubles& W) {
    const int d = data_.d;
    Matrix B;
    for (int node = 0; node < data_.n; ++node) {
      second_order_block(ConstMatrixMap(W.data() + static_cast<std::size_t>(node) * p_ * d, p_, d),
                         gens_, B);
      system_.add_diagonal_block(node, B);
    }
  }

  // e(Q) = sum_i c(A_i^T Q_i); with J, the per-node Jacobians dc/dxi_i (n blocks D x D).
  Vector prior_error(const AlignedDoubles& Qc, std::vector<Matrix>* J) const {
    Vector total = Vector::Zero(D_), c;
    Matrix Ji;
    if (J) J->resize(data_.n);
    for (int node = 0; node < data_.n; ++node) {
      const Matrix A = block(anchors_, node).transpose() * block(Qc, node);
      cayley_local(A, gens_, c, J ? &(*J)[node] : nullptr);
      total += c;
    }
    return total;
  }

  void linearize_prior(const AlignedDoubles& Qc) {
    std::vector<Matrix> J;
    const Vector e = prior_error(Qc, &J);
    const double root = std::sqrt(beta_);
    U_.resize(static_cast<Index>(data_.n) * D_, D_);
    for (int node = 0; node < data_.n; ++node) {
      U_.middleRows(static_cast<Index>(node) * D_, D_) = root * J[node].transpose();
      g_.segment(static_cast<Index>(node) * D_, D_).noalias() -= beta_ * J[node].transpose() * e;
    }
  }
};

}  // namespace shonan
