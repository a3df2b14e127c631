// Level p of SE-Sync's translation-explicit relaxation, natively (shonan_gtsam.poses): the
// cost F(S, t) = sum kappa ||S_j - S_i R_ij||^2 + tau ||t_j - t_i - S_i t_ij||^2 on
// (S_i = Q_i P in St(d, p), t_i in R^p), the damped Newton system of GTSAM's error 0.5 F on
// the node graph's block pattern (blocks of D + p per node: D = d(d-1)/2 + (p-d) d Stiefel
// tangent coordinates, then p translation coordinates), its sparse Cholesky factorization
// (cpp/block_system.hpp: symbolic analysis once, numeric per trial) and the retraction
// (Q_i cay(sum_k x_k G_k), t_i + dt_i) with the generators G_k = e_a e_b^T - e_b e_a^T
// (b < d, a > b) in the order b = 0..d-1, a = b+1..p-1 (their first d columns span the tangent
// space of St(d, p) at Q_i P). The loops poll cpp/interrupt.hpp's hook.
#pragma once
#include <Eigen/Dense>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "aligned.hpp"
#include "block_system.hpp"
#include "interrupt.hpp"
#include "level_solver.hpp"
#include "so.hpp"
#include "types.hpp"

namespace shonan {

// The generators of St(d, p)'s tangent coordinates: (row a, col b) for b = 0..d-1,
// a = b+1..p-1 (G e_b = e_a, G e_a = -e_b).
inline std::vector<Generator> stiefel_generators(int p, int d) {
  std::vector<Generator> gens;
  for (int b = 0; b < d; ++b)
    for (int a = b + 1; a < p; ++a) gens.push_back({a, b});
  return gens;
}

class PoseLevelSolver {
 public:
  // edges: 2m indices; R: m row-major d x d rotations; t: m d-vectors; kappa, tau: m
  // weights (all checked: indices in 0..n-1, finite, weights positive). analysis: a
  // symbolic analysis of the node graph with (D + p) x (D + p) blocks to share, or null.
  PoseLevelSolver(int n, int p, int d, const std::int64_t* edges, const double* R,
                  const double* t, const double* kappa, const double* tau, std::size_t m,
                  SupernodalCholesky::Analysis analysis = nullptr)
      : data_((check_level(n, p, d, m), n), d, edges, R, kappa, m),
        p_(p), gens_(stiefel_generators(p, d)), D_(static_cast<int>(gens_.size())),
        width_(D_ + p), t_(t, t + m * d), tau_(tau, tau + m) {
    for (std::size_t k = 0; k < m; ++k) {
      if (!std::isfinite(tau[k]) || tau[k] <= 0)
        throw std::invalid_argument("translation weight of edge " + std::to_string(k) +
                                    " must be finite and positive");
      for (int r = 0; r < d; ++r)
        if (!std::isfinite(t[k * d + r]))
          throw std::invalid_argument("translation of edge " + std::to_string(k) +
                                      " is not finite");
    }
    active_columns(gens_, d, active_, active_count_);
    system_ = BlockSystem(n, data_.i, data_.j, width_, std::move(analysis));
  }

  int n() const { return data_.n; }
  int p() const { return p_; }
  int d() const { return data_.d; }
  int tangent_dim() const { return D_; }
  int width() const { return width_; }

  // F(S, t) at Q (n row-major p x p blocks, S = Q P) and t (n p-vectors).
  double cost(const double* Q, const double* t) const {
    std::lock_guard<std::mutex> lock(mutex_);
    const AlignedDoubles Qc = column_major_blocks(Q, data_.n, p_);
    check_finite(t);
    const int d = data_.d;
    double total = 0.0;
    Matrix E(p_, d);
    Vector et(p_);
    for (std::size_t k = 0; k < data_.m(); ++k) {
      if ((k & 4095) == 0) interrupt::poll();
      residuals(Qc, t, k, E, et);
      total += data_.kappa[k] * E.squaredNorm() + tau_[k] * et.squaredNorm();
    }
    return total;
  }

  // Assemble J^T W J (+ B, the exact second-order blocks, when newton) and g = -J^T W e of
  // 0.5 F at (Q, t). Per edge, with A_k = Q_i G_k P, E = S_j - S_i R_ij, e = t_j - t_i -
  // S_i t_ij and V = [A_1 t_ij ... A_D t_ij] (p x D): the rotation blocks as
  // cpp/level_solver.hpp's (entries of Q^T Q and Q^T E products, G_k P's signed unit
  // columns), and the translation residual's d e = dt_j - dt_i - V x_i gives tau times
  // [[V^T V, V^T], [V, I]] on node i, [[0, 0], [0, I]] on node j, [[0, -V^T], [0, -I]] on
  // (i, j), gradient tau (V^T e, e) on i and -tau (0, e) on j. B_i = sym <[W_i, 0], G_k G_l>
  // on the x coordinates, W_i = Q_i^T (the Euclidean gradient of 0.5 F in S_i).
  void linearize(const double* Q, const double* t, bool newton) {
    std::lock_guard<std::mutex> lock(mutex_);
    const AlignedDoubles Qc = column_major_blocks(Q, data_.n, p_);
    check_finite(t);
    const int d = data_.d, n = data_.n;
    system_.clear();
    g_.setZero(static_cast<Index>(n) * width_);
    AlignedDoubles W(newton ? static_cast<std::size_t>(n) * p_ * d : 0, 0.0);
    struct Unfinished {  // a stop (cpp/interrupt.hpp) mid-assembly leaves no linearization
      Vector& g;
      bool done = false;
      ~Unfinished() { if (!done) g.resize(0); }
    } unfinished{g_};
    if (p_ == 2 && d == 2) assemble<2, 2>(Qc, t, newton, W);
    else if (p_ == 3 && d == 2) assemble<3, 2>(Qc, t, newton, W);
    else if (p_ == 4 && d == 2) assemble<4, 2>(Qc, t, newton, W);
    else if (p_ == 3 && d == 3) assemble<3, 3>(Qc, t, newton, W);
    else if (p_ == 4 && d == 3) assemble<4, 3>(Qc, t, newton, W);
    else if (p_ == 5 && d == 3) assemble<5, 3>(Qc, t, newton, W);
    else assemble<Eigen::Dynamic, Eigen::Dynamic>(Qc, t, newton, W);
    if (newton) {
      Matrix B;
      for (int node = 0; node < n; ++node) {
        second_order_block(
            ConstMatrixMap(W.data() + static_cast<std::size_t>(node) * p_ * d, p_, d), gens_, B);
        system_.add_diagonal_block(node, B);
      }
    }
    unfinished.done = true;
  }

  // Solve (J^T W J [+ B] + lambda I) delta = g at the last linearization: delta (n (D + p),
  // node-major [x_i, dt_i]) or nothing when the damped matrix is not positive definite.
  std::optional<Vector> solve(double lambda) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!std::isfinite(lambda) || lambda < 0)
      throw std::invalid_argument("lambda must be finite and >= 0");
    if (g_.size() == 0) throw std::logic_error("PoseLevelSolver.solve before linearize");
    if (!system_.factor(lambda)) return std::nullopt;
    Vector delta = system_.factorization().solve(g_);
    if (!delta.allFinite()) return std::nullopt;
    return delta;
  }

  // (Q_i cay(sum_k x_ik G_k), t_i + dt_i) for delta (n (D + p)): Q, Qout n row-major p x p
  // blocks, t, tout n p-vectors.
  void retract(const double* Q, const double* t, const double* delta, double* Qout,
               double* tout) const {
    const int n = data_.n, w = width_;
    const std::size_t total = static_cast<std::size_t>(n) * p_;
    for (std::size_t k = 0; k < total * p_; ++k)
      if (!std::isfinite(Q[k])) throw std::invalid_argument("Q is not finite");
    check_finite(t);
    for (std::size_t k = 0; k < static_cast<std::size_t>(n) * w; ++k)
      if (!std::isfinite(delta[k])) throw std::invalid_argument("delta is not finite");
    std::vector<double> xi(static_cast<std::size_t>(n) * D_);
    for (int node = 0; node < n; ++node)
      for (int a = 0; a < p_ + D_; ++a) {
        const double v = delta[static_cast<std::size_t>(node) * w + a];
        if (a < D_) xi[static_cast<std::size_t>(node) * D_ + a] = v;
        else tout[static_cast<std::size_t>(node) * p_ + a - D_] =
            t[static_cast<std::size_t>(node) * p_ + a - D_] + v;
      }
    cayley_retract_blocks(Q, xi.data(), Qout, n, p_, gens_);
  }

  double factor_flops() const { return system_.factor_flops(); }
  long system_nonzeros() const { return system_.nonzeros(); }
  double solve_bytes() const { return system_.factor_bytes(); }

  // The last linearization's (undamped) lower triangle and right-hand side, for tests.
  SparseMatrix hessian() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return system_.matrix();
  }
  Vector gradient() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return g_;
  }

 private:
  LevelMeasurements data_;
  int p_;
  std::vector<Generator> gens_;
  int D_, width_;
  std::vector<double> t_, tau_;                 // m row-major d-vectors, m weights
  std::vector<std::array<Column, 2>> active_;   // per generator, the non-zero columns of G_k P
  std::vector<int> active_count_;
  BlockSystem system_;
  Vector g_;
  mutable std::mutex mutex_;

  ConstMatrixMap block(const AlignedDoubles& Qc, int node) const {
    return ConstMatrixMap(Qc.data() + static_cast<std::size_t>(node) * p_ * p_, p_, p_);
  }

  void check_finite(const double* t) const {
    for (std::size_t k = 0; k < static_cast<std::size_t>(data_.n) * p_; ++k)
      if (!std::isfinite(t[k])) throw std::invalid_argument("t is not finite");
  }

  // linearize's pass over the edges with p = P and d = Dd fixed at compile time (the levels
  // met most), or Eigen::Dynamic for any: as cpp/level_solver.hpp's assemble.
  template <int P, int Dd>
  void assemble(const AlignedDoubles& Qc, const double* t, bool newton, AlignedDoubles& W) {
    constexpr bool fixed = P != Eigen::Dynamic;
    constexpr int DT = fixed ? Dd * (Dd - 1) / 2 + (P - Dd) * Dd : Eigen::Dynamic;
    constexpr int WT = fixed ? DT + P : Eigen::Dynamic;
    using PxP = Eigen::Matrix<double, P, P>;
    using PxD = Eigen::Matrix<double, P, Dd>;
    using DxD = Eigen::Matrix<double, Dd, Dd>;
    using PxT = Eigen::Matrix<double, P, DT>;
    using PVec = Eigen::Matrix<double, P, 1>;
    using DVec = Eigen::Matrix<double, Dd, 1>;
    using Block = Eigen::Matrix<double, WT, WT>;
    const int d = data_.d, n = data_.n, p = p_, D = D_, w = width_;
    const std::size_t pp = static_cast<std::size_t>(p) * p;
    auto node_block = [&](int node) { return Eigen::Map<const PxP>(Qc.data() + node * pp, p, p); };
    std::vector<PxP, Eigen::aligned_allocator<PxP>> gram(n);
    for (int node = 0; node < n; ++node)
      gram[node].noalias() = node_block(node).transpose() * node_block(node);
    PxD E(p, d), Fi(p, d), Fj(p, d), T(p, d);
    PxP cross(p, p);
    DxD M(d, d);
    PxT V(p, D);
    PVec et(p), Ti(p);
    Block Hii = Block::Zero(w, w), Hjj = Block::Zero(w, w), Hij = Block::Zero(w, w);
    Eigen::Matrix<double, DT, 1> gi(D), gj(D);
    for (std::size_t k = 0; k < data_.m(); ++k) {
      if ((k & 511) == 0) interrupt::poll();
      const int i = data_.i[k], j = data_.j[k];
      const double kap = data_.kappa[k], tau = tau_[k];
      const auto Qi = node_block(i), Qj = node_block(j);
      const Eigen::Map<const DxD> R(data_.R.data() + k * d * d, d, d);
      const Eigen::Map<const DVec> tij(t_.data() + k * d, d);
      E.noalias() = Qj.template leftCols<Dd>(d) - Qi.template leftCols<Dd>(d) * R;
      et = Eigen::Map<const PVec>(t + static_cast<std::size_t>(j) * p, p) -
           Eigen::Map<const PVec>(t + static_cast<std::size_t>(i) * p, p);
      et.noalias() -= Qi.template leftCols<Dd>(d) * tij;
      Fj.noalias() = Qj.transpose() * E;
      T.noalias() = Qi.transpose() * E;
      Fi.noalias() = T * R.transpose();
      Ti.noalias() = Qi.transpose() * et;
      cross.noalias() = Qi.transpose() * Qj;
      M.noalias() = R * R.transpose();
      rotation_terms(active_, active_count_, kap, Fi, Fj, cross, gram[i], gram[j], M, R, gi, gj,
                     Hii, Hjj, Hij);
      for (int a = 0; a < D; ++a) {  // the translation residual's V column and gradient
        const Column* ka = active_[a].data();
        double gt = 0.0;
        V.col(a).setZero();
        for (int s = 0; s < active_count_[a]; ++s) {
          gt += ka[s].sign * tij(ka[s].col) * Ti(ka[s].u);
          V.col(a) += (ka[s].sign * tij(ka[s].col)) * Qi.col(ka[s].u);
        }
        g_(static_cast<Index>(i) * w + a) += kap * gi(a) + tau * gt;
        g_(static_cast<Index>(j) * w + a) -= kap * gj(a);
      }
      // the translation residual's blocks (lower triangles of Hii, Hjj suffice)
      Hii.topLeftCorner(D, D).template triangularView<Eigen::Lower>() +=
          (tau * (V.transpose() * V)).eval();
      Hii.bottomLeftCorner(p, D) = tau * V;
      Hii.bottomRightCorner(p, p) = tau * PxP::Identity(p, p);
      Hjj.bottomRightCorner(p, p) = tau * PxP::Identity(p, p);
      Hij.topRightCorner(D, p) = -tau * V.transpose();
      Hij.bottomRightCorner(p, p) = -tau * PxP::Identity(p, p);
      system_.add_diagonal_block(i, Hii);
      system_.add_diagonal_block(j, Hjj);
      system_.add_edge_block(k, i, j, Hij);
      g_.segment(static_cast<Index>(i) * w + D, p) += tau * et;
      g_.segment(static_cast<Index>(j) * w + D, p) -= tau * et;
      if (newton) {   // W_j += kappa Q_j^T E, W_i -= kappa Q_i^T E R^T + tau Q_i^T e t_ij^T
        Eigen::Map<PxD>(W.data() + static_cast<std::size_t>(j) * p * d, p, d) += kap * Fj;
        Eigen::Map<PxD>(W.data() + static_cast<std::size_t>(i) * p * d, p, d) -=
            kap * Fi + tau * Ti * tij.transpose();
      }
    }
  }

  // E = S_j - S_i R_ij (p x d) and e = t_j - t_i - S_i t_ij of edge k.
  template <class Rot, class Trans>
  void residuals(const AlignedDoubles& Qc, const double* t, std::size_t k, Rot& E,
                 Trans& e) const {
    const int d = data_.d, i = data_.i[k], j = data_.j[k];
    const auto Si = block(Qc, i).leftCols(d);
    E.noalias() = block(Qc, j).leftCols(d) - Si * data_.rotation(k);
    const Eigen::Map<const Vector> tij(t_.data() + k * d, d);
    e = Eigen::Map<const Vector>(t + static_cast<std::size_t>(j) * p_, p_) -
        Eigen::Map<const Vector>(t + static_cast<std::size_t>(i) * p_, p_);
    e.noalias() -= Si * tij;
  }
};

}  // namespace shonan
