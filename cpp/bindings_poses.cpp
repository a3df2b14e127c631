// Bindings of cpp/pose_level.hpp: the native level of the pose staircase (shonan_gtsam.poses).
// Every array's shape is checked here, indices, finiteness and weights in the solver; the
// heavy calls run without the GIL, polling Python's signals (cpp/bindings_interrupt.hpp).
#include <nanobind/eigen/dense.h>
#include <nanobind/eigen/sparse.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/shared_ptr.h>

#include <cstdint>
#include <string>
#include <vector>

#include "bindings_arrays.hpp"
#include "bindings_interrupt.hpp"
#include "pose_bound.hpp"
#include "pose_level.hpp"

namespace nb = nanobind;
using namespace shonan;
using namespace shonan::bindings;

namespace {

// t must have shape (n, p) for the solver's n and p.
void check_translations(const Array2& t, std::size_t n, std::size_t p, const char* name) {
  if (t.shape(0) != n || t.shape(1) != p)
    throw std::invalid_argument(std::string(name) + " must have shape " + shape_text({n, p}) +
                                ", got " + shape_text({t.shape(0), t.shape(1)}));
}

}  // namespace

void bind_poses(nb::module_& m) {
  m.def("weighted_backward_bound",
        [](const SupernodalCholesky& factor, Array1 weight) {
          if (weight.shape(0) != static_cast<std::size_t>(factor.rows()))
            throw std::invalid_argument("weight must have shape (" +
                                        std::to_string(factor.rows()) + ",)");
          nb::gil_scoped_release release;
          return weighted_backward_bound(factor, weight.data());
        },
        nb::arg("factor"), nb::arg("weight"),
        "An upper bound on sum_ab w_a w_b |E_ab|, E = P A P^T - L L^T the residual of a "
        "positive definite Cholesky factor of A and w (N,) >= 0 weights on A's rows: "
        "sum_k c_k^2, c_k = sum_a |L_ak| w_perm(a) gamma_{r_a + 1}^(1/2) (cpp/pose_bound.hpp).");
  nb::class_<PoseLevelSolver>(
      m, "PoseLevelSolver",
      "Level p of SE-Sync's translation-explicit relaxation (shonan_gtsam.poses) on edges "
      "(m, 2) int64 in 0..n-1 with rotations R (m, d, d), translations t (m, d) and weights "
      "kappa, tau (m,): the cost F, the damped Gauss-Newton / Newton system of 0.5 F in "
      "blocks of D + p per node (St(d, p) tangent coordinates, then translations; pattern "
      "and symbolic factorization built once), its solution and the retraction.")
      .def("__init__",
           [](PoseLevelSolver* self, EdgeArray edges, Array3 R, Array2 t, Array1 kappa,
              Array1 tau, int n, int p, std::shared_ptr<CholeskyAnalysis> analysis) {
             const std::size_t m = edges.shape(0);
             if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (m, 2)");
             if (R.shape(0) != m || R.shape(1) != R.shape(2))
               throw std::invalid_argument("R must have shape (m, d, d) with m = len(edges) = " +
                                           std::to_string(m));
             const std::size_t d = R.shape(1);
             if (t.shape(0) != m || t.shape(1) != d)
               throw std::invalid_argument("t must have shape " + shape_text({m, d}));
             if (kappa.shape(0) != m || tau.shape(0) != m)
               throw std::invalid_argument("kappa and tau must have shape (m,) with m = " +
                                           std::to_string(m));
             if (d > static_cast<std::size_t>(std::max(p, 0)))
               throw std::invalid_argument("the level p must be at least d");
             interrupt::PythonHook hook;
             nb::gil_scoped_release release;
             new (self) PoseLevelSolver(n, p, static_cast<int>(d), edges.data(), R.data(),
                                        t.data(), kappa.data(), tau.data(), m,
                                        std::move(analysis));
           },
           nb::arg("edges"), nb::arg("R"), nb::arg("t"), nb::arg("kappa"), nb::arg("tau"),
           nb::arg("n"), nb::arg("p"), nb::kw_only(), nb::arg("analysis").none() = nb::none(),
           "``analysis``: a shared CholeskyAnalysis of the node graph (the problem's): itself "
           "where its blocks are the level's (D + p) x (D + p), else its node ordering (no new "
           "ordering); its node count must be n.")
      .def_prop_ro("n", &PoseLevelSolver::n)
      .def_prop_ro("p", &PoseLevelSolver::p)
      .def_prop_ro("d", &PoseLevelSolver::d)
      .def_prop_ro("tangent_dim", &PoseLevelSolver::tangent_dim,
                   "D = d(d-1)/2 + (p-d) d, the St(d, p) coordinates per node.")
      .def_prop_ro("width", &PoseLevelSolver::width, "D + p, the block size.")
      .def("cost",
           [](const PoseLevelSolver& s, Array3 Q, Array2 t) {
             check_stack(Q, s.n(), s.p(), "Q");
             check_translations(t, s.n(), s.p(), "t");
             interrupt::PythonHook hook;
             nb::gil_scoped_release release;
             return s.cost(Q.data(), t.data());
           },
           nb::arg("Q"), nb::arg("t"), "F(Q P, t) for Q (n, p, p) and t (n, p).")
      .def("linearize",
           [](PoseLevelSolver& s, Array3 Q, Array2 t, bool newton) {
             check_stack(Q, s.n(), s.p(), "Q");
             check_translations(t, s.n(), s.p(), "t");
             interrupt::PythonHook hook;
             nb::gil_scoped_release release;
             s.linearize(Q.data(), t.data(), newton);
           },
           nb::arg("Q"), nb::arg("t"), nb::arg("newton"),
           "Assemble J^T W J (+ the exact second-order blocks when newton) and the gradient "
           "-J^T W e of 0.5 F at (Q, t).")
      .def("solve",
           [](PoseLevelSolver& s, double lam) -> nb::object {
             std::optional<Vector> delta;
             {
               interrupt::PythonHook hook;
               nb::gil_scoped_release release;
               delta = s.solve(lam);
             }
             if (!delta) return nb::none();
             const std::size_t n = s.n(), w = s.width();
             return nb::cast(to_numpy(std::move(*delta), {n, w}));
           },
           nb::arg("lam"),
           "The step delta (n, D + p) of (H + lam I) delta = g at the last linearization, "
           "or None when H + lam I is not positive definite.")
      .def("retract",
           [](const PoseLevelSolver& s, Array3 Q, Array2 t, Array2 delta) {
             const std::size_t n = s.n(), p = s.p(), w = s.width();
             check_stack(Q, n, p, "Q");
             check_translations(t, n, p, "t");
             if (delta.shape(0) != n || delta.shape(1) != w)
               throw std::invalid_argument("delta must have shape " + shape_text({n, w}));
             std::vector<double> Qout(n * p * p), tout(n * p);
             {
               nb::gil_scoped_release release;
               s.retract(Q.data(), t.data(), delta.data(), Qout.data(), tout.data());
             }
             return nb::make_tuple(to_numpy(std::move(Qout), {n, p, p}),
                                   to_numpy(std::move(tout), {n, p}));
           },
           nb::arg("Q"), nb::arg("t"), nb::arg("delta"),
           "(Q_i cay(sum_k x_ik G_k), t_i + dt_i) for delta (n, D + p) rows [x_i, dt_i].")
      .def_prop_ro("factor_flops", &PoseLevelSolver::factor_flops,
                   "Predicted multiply-adds of one factorization of the damped system.")
      .def_prop_ro("system_nonzeros", &PoseLevelSolver::system_nonzeros,
                   "Stored entries (lower triangle) of the damped system.")
      .def_prop_ro("solve_bytes", &PoseLevelSolver::solve_bytes,
                   "Predicted peak bytes of one factorization, from the symbolic analysis.")
      .def("hessian", &PoseLevelSolver::hessian,
           "Lower triangle (n (D + p), n (D + p)) of the last linearization's undamped "
           "system matrix.")
      .def("gradient", &PoseLevelSolver::gradient, "Right-hand side -J^T W e (n (D + p),).");
}
