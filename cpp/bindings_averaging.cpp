// Bindings of cpp/averaging.hpp (Hartley et al.'s rotation averaging) as _core.averaging.
// Quaternions cross as (k, 4) float64 arrays in scipy's and Eigen's (x, y, z, w) order.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/tuple.h>

#include <cstdint>
#include <optional>

#include "averaging.hpp"
#include "bindings_arrays.hpp"
#include "checks.hpp"
#include "l1_step.hpp"

namespace nb = nanobind;
namespace avg = shonan::averaging;

namespace {

using QuatArray = nb::ndarray<const double, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu>;
using VectorArray = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using EdgeArray = nb::ndarray<const std::int64_t, nb::shape<-1, 2>, nb::c_contig, nb::device::cpu>;
using RotationArray = nb::ndarray<const double, nb::shape<-1, 3, 3>, nb::c_contig, nb::device::cpu>;
using QuatMatrix = Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>;
using RowMajor3 = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>;

avg::Quats quats(const QuatArray& a) {
  shonan::check_finite(a.data(), 4 * a.shape(0), "quaternions");
  avg::Quats q(a.shape(0));
  for (std::size_t k = 0; k < q.size(); ++k)
    q[k].coeffs() = Eigen::Map<const Eigen::Vector4d>(a.data() + 4 * k);
  return q;
}

avg::Quat quat(const Eigen::Vector4d& coeffs) {
  if (!coeffs.allFinite() || coeffs.norm() == 0.0)
    throw std::invalid_argument("a quaternion must be finite and non-zero");
  avg::Quat q;
  q.coeffs() = coeffs;
  return q.normalized();
}

avg::Weights weights(const VectorArray& a, std::size_t n) {
  if (a.shape(0) != n) throw std::invalid_argument("one weight per rotation is needed");
  shonan::check_finite(a.data(), n, "weights");
  for (std::size_t k = 0; k < n; ++k)
    if (a.data()[k] < 0) throw std::invalid_argument("weights must be >= 0");
  return avg::Weights(a.data(), a.data() + n);
}

QuatMatrix matrix(const avg::Quats& q) {
  QuatMatrix out(q.size(), 4);
  for (std::size_t k = 0; k < q.size(); ++k) out.row(k) = q[k].coeffs().transpose();
  return out;
}

avg::Penalty penalty(avg::Metric metric, int order) {
  if (order != 1 && order != 2) throw std::invalid_argument("order must be 1 or 2");
  return {metric, order};
}

// Node indices are checked as int64, before any narrowing to int (2^32 + 1 is not 1).
avg::Graph graph(int n, const EdgeArray& edges) {
  if (n < 1) throw std::invalid_argument("a graph needs n >= 1 nodes");
  std::vector<std::pair<int, int>> pairs(edges.shape(0));
  for (std::size_t e = 0; e < pairs.size(); ++e)
    pairs[e] = {shonan::checked_index(edges(e, 0), n, "edge index"),
                shonan::checked_index(edges(e, 1), n, "edge index")};
  return avg::Graph(n, pairs);
}

// The graph, measurements, weights and starting rotations of a sweep, checked and copied.
struct SweepInput {
  avg::Graph g;
  avg::Quats m;
  avg::Weights kappa;
  avg::Quats r;

  SweepInput(int n, const EdgeArray& edges, const QuatArray& measured, const VectorArray& w,
             const QuatArray& start)
      : g(graph(n, edges)), m(quats(measured)), kappa(weights(w, m.size())), r(quats(start)) {
    if (m.size() != edges.shape(0))
      throw std::invalid_argument("one measurement per edge is needed");
    if (static_cast<int>(r.size()) != n)
      throw std::invalid_argument("one start per node is needed");
  }
};

}  // namespace

void bind_averaging(nb::module_& m) {
  m.def("l1_residuals", [](EdgeArray edges, QuatArray measured, QuatArray q, VectorArray kappa,
                           double delta) {
          const std::size_t count = edges.shape(0), n = q.shape(0);
          if (measured.shape(0) != count || kappa.shape(0) != count)
            throw std::invalid_argument("one measurement and one weight per edge are needed");
          for (std::size_t e = 0; e < count; ++e)
            for (int end = 0; end < 2; ++end)
              shonan::checked_index(edges(e, end), static_cast<std::int64_t>(n), "edge index");
          std::vector<double> weight(count), rhs(3 * n, 0.0);
          {
            nb::gil_scoped_release release;
            shonan::l1_residuals(static_cast<std::int64_t>(count), edges.data(), measured.data(),
                                 q.data(), kappa.data(), delta, weight.data(), rhs.data());
          }
          return std::make_tuple(shonan::bindings::to_numpy(std::move(weight), {count}),
                                 shonan::bindings::to_numpy(std::move(rhs), {n, 3}));
        }, nb::arg("edges"), nb::arg("measured"), nb::arg("q"), nb::arg("kappa"), nb::arg("delta"),
        "The residual pass of one tangent-space L1 step (cpp/l1_step.hpp): (w (m,), rhs (n, 3)) "
        "with b_e = log(q_i m_e q_j^*), w_e = kappa_e / max(|b_e|, delta), rhs = -A^T diag(w) b; "
        "quaternions (x, y, z, w).");

  nb::module_ a = m.def_submodule(
      "averaging", "Hartley et al.'s rotation averaging on unit quaternions (x, y, z, w).");

  nb::enum_<avg::Metric>(a, "Metric")
      .value("geodesic", avg::Metric::Geodesic)
      .value("chordal", avg::Metric::Chordal)
      .value("quaternion", avg::Metric::Quaternion);
  nb::enum_<avg::Algorithm>(a, "Algorithm")
      .value("manton", avg::Algorithm::Manton)
      .value("weiszfeld", avg::Algorithm::Weiszfeld)
      .value("gradient", avg::Algorithm::Gradient)
      .value("svd", avg::Algorithm::SVD)
      .value("eigenvector", avg::Algorithm::Eigenvector)
      .value("signed_sum", avg::Algorithm::SignedSum);

  a.def("quaternions", [](RotationArray R) {
          avg::Quats q(R.shape(0));
          for (std::size_t k = 0; k < q.size(); ++k)
            q[k] = avg::Quat(avg::Mat3(RowMajor3(R.data() + 9 * k))).normalized();
          return matrix(q);
        }, nb::arg("R"), "Unit quaternions (n, 4) of rotation matrices (n, 3, 3).");

  a.def("mean", [](QuatArray q, VectorArray w, avg::Metric metric, int order,
                   avg::Algorithm algorithm, std::optional<Eigen::Vector4d> start, double tol,
                   int max_iterations) {
          const avg::Quats samples = quats(q);
          const avg::Weights weight = weights(w, samples.size());
          const avg::MeanSettings settings{penalty(metric, order), algorithm, tol, max_iterations};
          const std::optional<avg::Quat> s0 = start ? std::optional(quat(*start)) : std::nullopt;
          nb::gil_scoped_release release;
          const avg::Outcome out = avg::mean(settings, samples, weight, s0 ? &*s0 : nullptr);
          const double c = avg::cost(settings.g, samples, weight, out.q);
          return std::make_tuple(Eigen::Vector4d(out.q.coeffs()), c, out.iterations, out.converged);
        }, nb::arg("q"), nb::arg("w"), nb::arg("metric"), nb::arg("order"), nb::arg("algorithm"),
        nb::arg("start").none(), nb::arg("tol"), nb::arg("max_iterations"),
        "Single rotation mean: (quaternion, cost sum w d^order, iterations, converged).");

  a.def("cost", [](QuatArray q, VectorArray w, avg::Metric metric, int order, Eigen::Vector4d s) {
          const avg::Quats samples = quats(q);
          return avg::cost(penalty(metric, order), samples, weights(w, samples.size()), quat(s));
        }, nb::arg("q"), nb::arg("w"), nb::arg("metric"), nb::arg("order"), nb::arg("s"),
        "sum_i w_i d(R_i, S)^order.");

  a.def("best_sample", [](QuatArray q, VectorArray w, avg::Metric metric, int order) {
          const avg::Quats samples = quats(q);
          if (samples.empty()) throw std::invalid_argument("no rotations to choose from");
          const avg::Weights weight = weights(w, samples.size());
          nb::gil_scoped_release release;
          return avg::best_sample(penalty(metric, order), samples, weight);
        }, nb::arg("q"), nb::arg("w"), nb::arg("metric"), nb::arg("order"),
        "Index of the sample of least cost (Alg. 2 line 2; n^2 work).");

  a.def("conjugate_l1", [](QuatArray r, QuatArray l, VectorArray w, Eigen::Vector4d s0,
                           double tol, int max_iterations) {
          const avg::Quats rs = quats(r), ls = quats(l);
          if (rs.size() != ls.size()) throw std::invalid_argument("R and L differ in length");
          const avg::Weights weight = weights(w, rs.size());
          nb::gil_scoped_release release;
          const avg::Outcome out = avg::conjugate_l1(rs, ls, weight, quat(s0), tol, max_iterations);
          return std::make_tuple(Eigen::Vector4d(out.q.coeffs()), out.iterations, out.converged);
        }, nb::arg("r"), nb::arg("l"), nb::arg("w"), nb::arg("s0"), nb::arg("tol"),
        nb::arg("max_iterations"),
        "Alg. 4: S minimizing sum w d_angle(R_i S, S L_i): (quaternion, iterations, converged).");

  a.def("propagate", [](int n, EdgeArray edges, QuatArray measured) {
          const avg::Graph g = graph(n, edges);
          const avg::Quats m = quats(measured);
          if (m.size() != edges.shape(0))
            throw std::invalid_argument("one measurement per edge is needed");
          return matrix(avg::propagate(g, m, g.hub()));
        }, nb::arg("n"), nb::arg("edges"), nb::arg("m"),
        "Spanning-tree propagation r_j = m_e r_i from the node with most neighbours.");

  a.def("block_jacobi", [](int n, EdgeArray edges, QuatArray measured, VectorArray kappa,
                           QuatArray start, avg::Metric metric, int order,
                           avg::Algorithm algorithm, double inner_tol, int inner_max_iterations,
                           double tol, int max_sweeps) {
          SweepInput in(n, edges, measured, kappa, start);
          const avg::MeanSettings inner{penalty(metric, order), algorithm, inner_tol,
                                        inner_max_iterations};
          const auto update = [&](const avg::Quats& q, const avg::Weights& w, const avg::Quat& s) {
            return avg::mean(inner, q, w, &s).q;
          };
          nb::gil_scoped_release release;
          const avg::SweepOutcome out =
              avg::sweep(in.g, in.m, in.kappa, in.r, update, tol, max_sweeps);
          return std::make_tuple(matrix(in.r), out.sweeps, out.converged);
        }, nb::arg("n"), nb::arg("edges"), nb::arg("m"), nb::arg("kappa"), nb::arg("start"),
        nb::arg("metric"), nb::arg("order"), nb::arg("algorithm"), nb::arg("inner_tol"),
        nb::arg("inner_max_iterations"), nb::arg("tol"), nb::arg("max_sweeps"),
        "Alg. 5 sweeps, each node set to the mean of its neighbours' estimates: "
        "(r, sweeps, converged).");

  a.def("weiszfeld_sweeps", [](int n, EdgeArray edges, QuatArray measured, VectorArray kappa,
                               QuatArray start, double tol, int max_sweeps) {
          SweepInput in(n, edges, measured, kappa, start);
          const avg::Penalty l1{avg::Metric::Geodesic, 1};
          const auto update = [&](const avg::Quats& q, const avg::Weights& w, const avg::Quat& s) {
            return avg::Quat(s * avg::exp(avg::fixed_step(avg::descent(l1, q, w, s))));
          };
          nb::gil_scoped_release release;
          const avg::SweepOutcome out =
              avg::sweep(in.g, in.m, in.kappa, in.r, update, tol, max_sweeps);
          return std::make_tuple(matrix(in.r), out.sweeps, out.converged);
        }, nb::arg("n"), nb::arg("edges"), nb::arg("m"), nb::arg("kappa"), nb::arg("start"),
        nb::arg("tol"), nb::arg("max_sweeps"),
        "Sec. 7.5 sweeps of one Weiszfeld step per node: (r, sweeps, converged).");
}
