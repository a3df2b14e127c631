// Hartley, Trumpf, Dai, Li, "Rotation Averaging" (IJCV 2013): the sequential loops of single
// rotation averaging (Sec. 5), of conjugate averaging (Alg. 4) and the per-node sweeps of
// multiple rotation averaging (Alg. 5, Sec. 7.5), on unit quaternions. Eigen only.
//
// Quaternions are Eigen's (coefficients stored x, y, z, w, as scipy's as_quat). Rotations are
// compared through the angle of S^T R_i, and every step is a right perturbation S exp(x): the
// three metrics are bi-invariant, so this equals the paper's left form exp(x) S step for step.
#pragma once
#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace shonan::averaging {

using Quat = Eigen::Quaterniond;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Quats = std::vector<Quat>;
using Weights = std::vector<double>;

constexpr double kPi = 3.14159265358979323846;
// Angles below this are "at a sample": the L1 costs are not differentiable there.
constexpr double kCoincident = 1e-12;

// ------------------------------------------------------------------ SO(3) on quaternions

// Rotation angle in [0, pi] (accurate near 0 and near pi).
inline double angle(const Quat& q) { return 2.0 * std::atan2(q.vec().norm(), std::abs(q.w())); }

// Rotation vector theta * axis with theta in [0, pi] (either sign of q).
inline Vec3 log(const Quat& q) {
  const double s = q.vec().norm();
  const double w = std::abs(q.w());
  const double factor = s > 0 ? 2.0 * std::atan2(s, w) / s : 2.0 / w;
  return (q.w() < 0 ? -factor : factor) * q.vec();
}

inline Quat exp(const Vec3& x) {
  const double half = 0.5 * x.norm();
  const double sinc = half > 0 ? std::sin(half) / half : 1.0;
  Quat q;
  q.w() = std::cos(half);
  q.vec() = 0.5 * sinc * x;
  return q;
}

// ------------------------------------------------------------------ single rotation costs

enum class Metric { Geodesic, Chordal, Quaternion };

// d(R, S)^order as a function g of theta = d_angle(R, S) (Table 2): theta,
// 2 sqrt(2) sin(theta / 2), 2 sin(theta / 4).
struct Penalty {
  Metric metric;
  int order;

  double distance(double t) const {
    switch (metric) {
      case Metric::Geodesic: return t;
      case Metric::Chordal: return 2.0 * std::sqrt(2.0) * std::sin(0.5 * t);
      default: return 2.0 * std::sin(0.25 * t);
    }
  }
  double distance_slope(double t) const {
    switch (metric) {
      case Metric::Geodesic: return 1.0;
      case Metric::Chordal: return std::sqrt(2.0) * std::cos(0.5 * t);
      default: return 0.5 * std::cos(0.25 * t);
    }
  }
  double value(double t) const { const double d = distance(t); return order == 1 ? d : d * d; }
  double slope(double t) const {
    return order == 1 ? distance_slope(t) : 2.0 * distance(t) * distance_slope(t);
  }
  // The L1 costs have a cusp at theta = 0; for order 2, slope(t) / t -> 2 d'(0)^2 there.
  bool kinked() const { return order == 1; }
  double slope_over_angle_at_zero() const {
    const double c = distance_slope(0.0);
    return 2 * c * c;
  }
};

// C(S) = sum_i w_i d(R_i, S)^order (eq. 14, weighted).
inline double cost(const Penalty& g, const Quats& q, const Weights& w, const Quat& s) {
  const Quat sc = s.conjugate();
  double c = 0.0;
  for (std::size_t i = 0; i < q.size(); ++i) c += w[i] * g.value(angle(sc * q[i]));
  return c;
}

// The downhill direction of a cost sum_i w_i g(theta_i) at S in the tangent space at S
// (eq. 17 and, at a sample, eq. 18): r = sum over theta_i > 0 of w_i g'(theta_i) v_i / theta_i
// with v_i = log(S^T R_i); scale = sum_i w_i g'(theta_i) / theta_i (Weiszfeld's and Manton's
// step is r / scale); kink = sum over theta_i = 0 of w_i g'(0), the radius of the subgradient
// ball of the cusps, so S is a minimum of the L1 costs when |r| <= kink.
struct Descent {
  Vec3 r = Vec3::Zero();
  double scale = 0.0;
  double kink = 0.0;
  bool minimum() const { return r.norm() <= kink; }
};

inline Descent descent(const Penalty& g, const Quats& q, const Weights& w, const Quat& s) {
  Descent d;
  const Quat sc = s.conjugate();
  for (std::size_t i = 0; i < q.size(); ++i) {
    const Vec3 v = log(sc * q[i]);
    const double t = v.norm();
    if (t > kCoincident) {
      const double k = w[i] * g.slope(t) / t;
      d.r += k * v;
      d.scale += k;
    } else if (g.kinked()) {
      d.kink += w[i] * g.slope(0.0);
    } else {
      d.scale += w[i] * g.slope_over_angle_at_zero();
    }
  }
  return d;
}

// delta = r / scale: Manton's step (Alg. 1, the weighted mean of the logs) for g = theta^2,
// the Weiszfeld step (Sec. 5.4.1, eq. 20 in the tangent space) for g = theta. At a sample the
// Weiszfeld step is scaled by (1 - kink / |r|)^+ (Vardi & Zhang 2000), which is 0 exactly when
// eq. 18 says the sample is the minimum, instead of the paper's "displace the iterate".
inline Vec3 fixed_step(const Descent& d) {
  const double rn = d.r.norm();
  if (d.scale <= 0.0 || rn == 0.0) return Vec3::Zero();
  const double factor = d.kink > 0.0 ? std::max(0.0, 1.0 - d.kink / rn) : 1.0;
  return (factor / d.scale) * d.r;
}

// ------------------------------------------------------------------ iterations

struct Outcome {
  Quat q;
  int iterations;
  bool converged;
};

// S <- S exp(r / scale) until the step is below tol: Alg. 1 (geodesic L2) or the Weiszfeld
// algorithm of Sec. 5.4.1 (geodesic L1), depending on g.
inline Outcome fixed_step_iterations(const Penalty& g, const Quats& q, const Weights& w, Quat s,
                                     double tol, int max_iterations) {
  for (int it = 0; it < max_iterations; ++it) {
    const Vec3 delta = fixed_step(descent(g, q, w, s));
    if (delta.norm() < tol) return {s, it, true};
    s = (s * exp(delta)).normalized();
  }
  return {s, max_iterations, false};
}

// argmin over t in (0, pi] of phi(t) = C(s exp(t u)), from phi'(0+) = slope0 < 0: bracket a sign
// change of phi' by doubling from `guess`, then Illinois regula falsi on phi'. `direction(x)`
// returns the Descent at x, so phi'(t) = -direction(s exp(t u)).r . u.
template <class Direction>
double line_search(const Direction& direction, const Quat& s, const Vec3& u, double slope0,
                   double guess) {
  const auto slope = [&](double t) { return -direction(s * exp(t * u)).r.dot(u); };
  double a = 0.0, fa = slope0;
  double b = std::min(guess, kPi), fb = slope(b);
  while (fb < 0.0) {
    if (b >= kPi) return kPi;
    a = b;
    fa = fb;
    b = std::min(2.0 * b, kPi);
    fb = slope(b);
  }
  double t = b;
  int side = 0;
  for (int k = 0; k < 100 && b - a > 1e-15 + 1e-12 * b; ++k) {
    t = (a * fb - b * fa) / (fb - fa);
    const double ft = slope(t);
    if (std::abs(ft) <= 1e-14 * std::abs(slope0)) break;
    if (ft > 0.0) {
      b = t, fb = ft;
      if (side == 1) fa *= 0.5;
      side = 1;
    } else {
      a = t, fa = ft;
      if (side == -1) fb *= 0.5;
      side = -1;
    }
  }
  return t;
}

// Riemannian gradient descent with geodesic line search (Alg. 2, 3 and 4): at each S, stop if
// S is a minimum (eq. 18), else step S exp(t* u) along the unit downhill direction u; stop when
// the step t* = |s* r| is below tol. The step is halved while it does not lower the cost
// (the chordal and quaternion L1 costs are not convex along the line).
template <class Direction, class Cost>
Outcome line_search_descent(const Direction& direction, const Cost& cost, Quat s, double tol,
                            int max_iterations) {
  for (int it = 0; it < max_iterations; ++it) {
    const Descent d = direction(s);
    if (d.minimum()) return {s, it, true};
    const double rn = d.r.norm();
    const Vec3 u = d.r / rn;
    double t = line_search(direction, s, u, d.kink - rn, d.scale > 0 ? rn / d.scale : 1.0);
    const double c0 = cost(s);
    bool lower = cost(s * exp(t * u)) < c0;
    for (int k = 0; k < 60 && !lower; ++k) t *= 0.5, lower = cost(s * exp(t * u)) < c0;
    if (!lower || t < tol) return {s, it + 1, true};
    s = (s * exp(t * u)).normalized();
  }
  return {s, max_iterations, false};
}

// ------------------------------------------------------------------ closed forms

inline Mat3 nearest_rotation(const Mat3& M) {
  Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 D = Mat3::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

// Chordal L2 mean (Sec. 5.5): the rotation nearest to sum_i w_i R_i (SVD).
inline Quat chordal_svd(const Quats& q, const Weights& w) {
  Mat3 M = Mat3::Zero();
  for (std::size_t i = 0; i < q.size(); ++i) M += w[i] * q[i].toRotationMatrix();
  return Quat(nearest_rotation(M)).normalized();
}

// Chordal L2 mean in quaternions (Sec. 5.5): the top eigenvector of sum_i w_i r_i r_i^T.
inline Quat chordal_eigenvector(const Quats& q, const Weights& w) {
  Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
  for (std::size_t i = 0; i < q.size(); ++i) A += w[i] * q[i].coeffs() * q[i].coeffs().transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(A);
  Quat s;
  s.coeffs() = eig.eigenvectors().col(3);
  return s;
}

// Quaternion L2 mean (Thm 9): sum_i w_i eps_i r_i normalized, the signs eps_i chosen towards
// the current estimate (initially `reference`) until they no longer change. Each pass lowers
// sum_i w_i |t - eps_i r_i|^2, and inside a ball of radius pi/2 the first pass is already final.
inline Outcome signed_sum(const Quats& q, const Weights& w, Quat s, int max_iterations) {
  std::vector<bool> positive(q.size(), true);
  for (int it = 0; it < max_iterations; ++it) {
    bool changed = it == 0;
    Eigen::Vector4d t = Eigen::Vector4d::Zero();
    for (std::size_t i = 0; i < q.size(); ++i) {
      const bool p = q[i].coeffs().dot(s.coeffs()) >= 0.0;
      changed = changed || p != positive[i];
      positive[i] = p;
      t += (p ? w[i] : -w[i]) * q[i].coeffs();
    }
    if (!changed) return {s, it, true};
    s.coeffs() = t.normalized();
  }
  return {s, max_iterations, false};
}

// ------------------------------------------------------------------ single rotation averaging

enum class Algorithm { Manton, Weiszfeld, Gradient, SVD, Eigenvector, SignedSum };

struct MeanSettings {
  Penalty g;
  Algorithm algorithm;
  double tol;
  int max_iterations;
};

inline Outcome closed_form(const Algorithm a, const Quats& q, const Weights& w) {
  if (a == Algorithm::SVD) return {chordal_svd(q, w), 0, true};
  return {chordal_eigenvector(q, w), 0, true};
}

// The paper's starting point of each iterative mean when none is given: R_1 (Alg. 1), the
// geodesic L2 mean (Sec. 5.4.1 step 1, and the alternative to Alg. 2 line 2 suggested below
// it), the chordal L2 mean (Alg. 3 line 2), the quaternion L2 mean (its analogue for Sec. 5.8).
inline Outcome mean(const MeanSettings& settings, const Quats& q, const Weights& w,
                    const Quat* start);

inline Quat default_start(const MeanSettings& s, const Quats& q, const Weights& w) {
  if (s.algorithm == Algorithm::Manton || s.algorithm == Algorithm::SignedSum) return q[0];
  const Penalty l2{s.g.metric, 2};
  switch (s.g.metric) {
    case Metric::Geodesic:
      return mean({l2, Algorithm::Manton, s.tol, s.max_iterations}, q, w, nullptr).q;
    case Metric::Chordal: return chordal_svd(q, w);
    default: return mean({l2, Algorithm::SignedSum, s.tol, s.max_iterations}, q, w, nullptr).q;
  }
}

inline Outcome mean(const MeanSettings& settings, const Quats& q, const Weights& w,
                    const Quat* start) {
  if (q.empty()) throw std::invalid_argument("no rotations to average");
  const Algorithm a = settings.algorithm;
  if (a == Algorithm::SVD || a == Algorithm::Eigenvector) return closed_form(a, q, w);
  const Quat s = start ? *start : default_start(settings, q, w);
  switch (a) {
    case Algorithm::SignedSum: return signed_sum(q, w, s, settings.max_iterations);
    case Algorithm::Manton:
    case Algorithm::Weiszfeld:
      return fixed_step_iterations(settings.g, q, w, s, settings.tol, settings.max_iterations);
    default: {
      const auto direction = [&](const Quat& x) { return descent(settings.g, q, w, x); };
      const auto c = [&](const Quat& x) { return cost(settings.g, q, w, x); };
      return line_search_descent(direction, c, s, settings.tol, settings.max_iterations);
    }
  }
}

// Alg. 2 line 2: the sample of least cost (n^2 distance evaluations).
inline std::size_t best_sample(const Penalty& g, const Quats& q, const Weights& w) {
  std::size_t best = 0;
  double lowest = cost(g, q, w, q[0]);
  for (std::size_t k = 1; k < q.size(); ++k) {
    const double c = cost(g, q, w, q[k]);
    if (c < lowest) lowest = c, best = k;
  }
  return best;
}

// ------------------------------------------------------------------ conjugate averaging

// C(S) = sum_i w_i d_angle(R_i S, S L_i) (Sec. 6.3), theta_i the angle of A_i L_i with
// A_i = S^T R_i^T S.
struct ConjugateL1 {
  const Quats& r;
  const Quats& l;
  const Weights& w;

  double operator()(const Quat& s) const {
    double c = 0.0;
    for (std::size_t i = 0; i < r.size(); ++i)
      c += w[i] * angle((r[i] * s).conjugate() * (s * l[i]));
    return c;
  }
  // d theta_i / dx at S exp(x) is (log(L_i A_i) - log(A_i L_i)) / theta_i: Alg. 4 line 4's
  // summand with the opposite sign. Terms at theta_i = 0 are left out (their subgradient set is
  // not a ball, so no eq. 18 test); the line search then stops where no step lowers C.
  Descent direction(const Quat& s) const {
    Descent d;
    for (std::size_t i = 0; i < r.size(); ++i) {
      const Quat a = s.conjugate() * r[i].conjugate() * s;
      const Quat al = a * l[i];
      const double t = angle(al);
      if (t <= kCoincident) continue;
      d.r -= (w[i] / t) * (log(l[i] * a) - log(al));
      d.scale += w[i] / t;
    }
    return d;
  }
};

inline Outcome conjugate_l1(const Quats& r, const Quats& l, const Weights& w, const Quat& s0,
                            double tol, int max_iterations) {
  const ConjugateL1 f{r, l, w};
  const auto direction = [&](const Quat& x) { return f.direction(x); };
  return line_search_descent(direction, f, s0, tol, max_iterations);
}

// ------------------------------------------------------------------ multiple rotation averaging

// The measurement graph in the paper's convention: edge e = (i, j) carries m_e with
// r_j ~ m_e r_i (R_ij R_i = R_j, Sec. 7).
class Graph {
 public:
  struct Incidence {
    int other;
    int edge;
    bool tail;  // this node is i of the edge (i, other)
  };

  Graph(int n, const std::vector<std::pair<int, int>>& edges) : start_(n + 1, 0) {
    for (const auto& [i, j] : edges) {
      if (i < 0 || j < 0 || i >= n || j >= n)
        throw std::invalid_argument("edge index out of range");
      ++start_[i + 1], ++start_[j + 1];
    }
    for (int k = 0; k < n; ++k) start_[k + 1] += start_[k];
    incidences_.resize(start_[n]);
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (int e = 0; e < static_cast<int>(edges.size()); ++e) {
      const auto [i, j] = edges[e];
      incidences_[fill[i]++] = {j, e, true};
      incidences_[fill[j]++] = {i, e, false};
    }
  }
  int n() const { return static_cast<int>(start_.size()) - 1; }
  const Incidence* begin(int k) const { return incidences_.data() + start_[k]; }
  const Incidence* end(int k) const { return incidences_.data() + start_[k + 1]; }

  // The node with the most distinct neighbours (Sec. 7.5 step 1; lowest index on ties).
  int hub() const {
    std::vector<int> seen(n(), -1);
    int best = 0, most = -1;
    for (int k = 0; k < n(); ++k) {
      int count = 0;
      for (auto it = begin(k); it != end(k); ++it)
        if (seen[it->other] != k) seen[it->other] = k, ++count;
      if (count > most) most = count, best = k;
    }
    return best;
  }

 private:
  std::vector<int> start_;
  std::vector<Incidence> incidences_;
};

// The neighbour's estimate of this node: m_e r_other if this node is j, m_e^-1 r_other if i.
inline Quat estimate(const Graph::Incidence& e, const Quats& m, const Quats& r) {
  return e.tail ? m[e.edge].conjugate() * r[e.other] : m[e.edge] * r[e.other];
}

// Breadth-first spanning tree from `root` with r_root = 1, propagating r_j = m_e r_i (or its
// inverse) along tree edges (Sec. 7.1.2 steps 2-3, Sec. 7.5 step 1, Alg. 5 line 1).
inline Quats propagate(const Graph& g, const Quats& m, int root) {
  Quats r(g.n(), Quat::Identity());
  std::vector<bool> reached(g.n(), false);
  std::vector<int> queue{root};
  reached[root] = true;
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const int k = queue[head];
    for (auto it = g.begin(k); it != g.end(k); ++it) {
      if (reached[it->other]) continue;
      reached[it->other] = true;
      r[it->other] = it->tail ? m[it->edge] * r[k] : m[it->edge].conjugate() * r[k];
      queue.push_back(it->other);
    }
  }
  if (static_cast<int>(queue.size()) != g.n())
    throw std::invalid_argument("graph is not connected");
  return r;
}

struct SweepOutcome {
  int sweeps;
  bool converged;
};

// Gauss-Seidel sweeps over the nodes in index order: each r_j <- update(estimates of r_j from
// its neighbours, their weights, r_j), new values used at once (Alg. 5 lines 3-5, Sec. 7.5
// step 2); stops when no rotation moved by tol (radians) in a sweep.
template <class Update>
SweepOutcome sweep(const Graph& g, const Quats& m, const Weights& kappa, Quats& r,
                   const Update& update, double tol, int max_sweeps) {
  Quats estimates;
  Weights w;
  for (int s = 0; s < max_sweeps; ++s) {
    double moved = 0.0;
    for (int j = 0; j < g.n(); ++j) {
      estimates.clear(), w.clear();
      for (auto it = g.begin(j); it != g.end(j); ++it) {
        estimates.push_back(estimate(*it, m, r));
        w.push_back(kappa[it->edge]);
      }
      const Quat next = update(estimates, w, r[j]).normalized();
      moved = std::max(moved, angle(r[j].conjugate() * next));
      r[j] = next;
    }
    if (moved < tol) return {s + 1, true};
  }
  return {max_sweeps, false};
}

}  // namespace shonan::averaging
