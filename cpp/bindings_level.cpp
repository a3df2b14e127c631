// Bindings of cpp/level_solver.hpp: the native level solver of the staircase.
// Every array is checked here (shape) and in the solver (indices, finiteness); the heavy
// calls run without the GIL, polling Python's signals (cpp/bindings_interrupt.hpp: Ctrl-C
// raises KeyboardInterrupt within milliseconds).
#include <nanobind/eigen/dense.h>
#include <nanobind/eigen/sparse.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/shared_ptr.h>

#include <cstdint>
#include <string>

#include "bindings_arrays.hpp"
#include "bindings_interrupt.hpp"
#include "level_solver.hpp"

namespace nb = nanobind;
using namespace shonan;
using namespace shonan::bindings;

namespace {

// The measurement dimension d, after checking the arrays' shapes against each other.
int measurement_dim(const EdgeArray& edges, const Array3& R, const Array1& kappa, int p) {
  const std::size_t m = edges.shape(0);
  if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (m, 2)");
  if (R.shape(0) != m || R.shape(1) != R.shape(2))
    throw std::invalid_argument("R must have shape (m, d, d) with m = len(edges) = " +
                                std::to_string(m));
  if (kappa.shape(0) != m)
    throw std::invalid_argument("kappa must have shape (m,) with m = " + std::to_string(m));
  if (R.shape(1) > static_cast<std::size_t>(std::max(p, 0)))
    throw std::invalid_argument("the level p must be at least d");
  return static_cast<int>(R.shape(1));
}

// LevelSolver.solve_pcg for a preconditioner of either precision: (status, delta or None,
// iterations).
template <typename Factor>
nb::tuple solve_pcg(LevelSolver& s, double lam, double rtol, int max_iterations,
                    const Factor* preconditioner, double scale) {
  LevelSolver::PcgResult result;
  {
    interrupt::PythonHook hook;
    nb::gil_scoped_release release;
    result = s.solve_pcg(lam, rtol, max_iterations, preconditioner, scale);
  }
  static const char* names[] = {"converged", "indefinite", "not converged"};
  const char* status = names[static_cast<int>(result.status)];
  if (result.status == LevelSolver::PcgStatus::Indefinite)
    return nb::make_tuple(status, nb::none(), result.iterations);
  const std::size_t n = s.n(), D = s.tangent_dim();
  return nb::make_tuple(status, to_numpy(std::move(result.delta), {n, D}), result.iterations);
}

}  // namespace

void bind_level(nb::module_& m) {
  interrupt::bind_exceptions(m);
  nb::class_<LevelSolver>(
      m, "LevelSolver",
      "The level-p problem of the staircase (Shonan eq. 44-49) on the node graph of edges "
      "(m, 2) int64 in 0..n-1, measurements R (m, d, d) and weights kappa (m,): cost, the "
      "damped Gauss-Newton / Newton system of GTSAM's error 0.5 f (block-sparse, pattern and "
      "symbolic factorization built once) and its solution.")
      .def("__init__",
           [](LevelSolver* self, EdgeArray edges, Array3 R, Array1 kappa, int n, int p,
              std::shared_ptr<CholeskyAnalysis> analysis) {
             const int d = measurement_dim(edges, R, kappa, p);
             interrupt::PythonHook hook;
             nb::gil_scoped_release release;
             new (self) LevelSolver(n, p, d, edges.data(), R.data(), kappa.data(),
                                    edges.shape(0), std::move(analysis));
           },
           nb::arg("edges"), nb::arg("R"), nb::arg("kappa"), nb::arg("n"), nb::arg("p"),
           nb::kw_only(), nb::arg("analysis").none() = nb::none(),
           "``analysis``: a shared CholeskyAnalysis of the node graph (the problem's): itself "
           "where its blocks are the level's D x D, else its node ordering (no new ordering); "
           "its node count must be n.")
      .def_prop_ro("n", &LevelSolver::n)
      .def_prop_ro("p", &LevelSolver::p)
      .def_prop_ro("d", &LevelSolver::d)
      .def_prop_ro("tangent_dim", &LevelSolver::tangent_dim, "D = p(p-1)/2.")
      .def_prop_ro("has_prior", &LevelSolver::has_prior)
      .def("set_prior",
           [](LevelSolver& s, Array3 anchors, double beta) {
             check_stack(anchors, s.n(), s.p(), "anchors");
             nb::gil_scoped_release release;
             s.set_prior(anchors.data(), beta);
           },
           nb::arg("anchors"), nb::arg("beta"),
           "Karcher-mean prior beta ||sum_i c(A_i^T Q_i)||^2 (c: gtsam.SOn's Cayley chart) "
           "anchored at A (n, p, p); beta = 0 removes it.")
      .def("cost",
           [](const LevelSolver& s, Array3 Q) {
             check_stack(Q, s.n(), s.p(), "Q");
             interrupt::PythonHook hook;
             nb::gil_scoped_release release;
             return s.cost(Q.data());
           },
           nb::arg("Q"),
           "f(Q) = sum kappa ||Q_j P - Q_i P R_ij||^2 (+ the prior's beta ||e||^2) for Q (n, p, p).")
      .def("linearize",
           [](LevelSolver& s, Array3 Q, bool newton) {
             check_stack(Q, s.n(), s.p(), "Q");
             interrupt::PythonHook hook;
             nb::gil_scoped_release release;
             s.linearize(Q.data(), newton);
           },
           nb::arg("Q"), nb::arg("newton"),
           "Assemble J^T W J (+ the exact second-order blocks when newton, + the prior's "
           "beta J_K^T J_K) and the gradient -J^T W e at Q.")
      .def("solve",
           [](LevelSolver& s, double lam) -> nb::object {
             std::optional<Vector> delta;
             {
               interrupt::PythonHook hook;
               nb::gil_scoped_release release;
               delta = s.solve(lam);
             }
             if (!delta) return nb::none();
             const std::size_t n = s.n(), D = s.tangent_dim();
             return nb::cast(to_numpy(std::move(*delta), {n, D}));
           },
           nb::arg("lam"),
           "The step delta (n, D) of the damped system (H + lam I) delta = g at the last "
           "linearization, or None when H + lam I is not positive definite.")
      .def("solve_pcg", &solve_pcg<SupernodalCholesky>, nb::arg("lam"), nb::arg("rtol"),
           nb::arg("max_iterations"), nb::arg("preconditioner").none() = nb::none(),
           nb::arg("scale") = 1.0,
           "(status, delta, iterations): preconditioned CG on the system of ``solve`` from 0 "
           "until ||r|| <= rtol ||g||, preconditioned block-Jacobi or, given a positive "
           "definite Cholesky ``preconditioner`` F (Cholesky or SingleCholesky) of the "
           "system's size, by r -> scale F^-1 r; status 'converged', 'indefinite' (delta "
           "None: H + lam I is not positive definite) or 'not converged' (the last iterate).")
      .def("solve_pcg", &solve_pcg<SingleSupernodalCholesky>, nb::arg("lam"), nb::arg("rtol"),
           nb::arg("max_iterations"), nb::arg("preconditioner"), nb::arg("scale") = 1.0)
      .def_prop_ro("factor_flops", &LevelSolver::factor_flops,
                   "Predicted multiply-adds of one factorization of the damped system.")
      .def_prop_ro("system_nonzeros", &LevelSolver::system_nonzeros,
                   "Stored entries (lower triangle) of the damped system.")
      .def_prop_ro("solve_bytes", &LevelSolver::solve_bytes,
                   "Predicted peak bytes of one solve: the factorization's, from the symbolic "
                   "analysis, plus Woodbury's dense blocks with a prior.")
      .def("hessian", &LevelSolver::hessian,
           "Lower triangle (n D, n D) of the last linearization's undamped system matrix.")
      .def("gradient", &LevelSolver::gradient, "Right-hand side -J^T W e (n D,).")
      .def("prior_factor", &LevelSolver::prior_factor,
           "U = sqrt(beta) J_K^T (n D, D) of the prior at the last linearization.");

  m.def("cayley_retract",
        [](Array3 Q, Array2 xi) {
          const std::size_t n = Q.shape(0), p = Q.shape(1);
          if (Q.shape(2) != p || p < 2 || p > 64)
            throw std::invalid_argument("Q must have shape (n, p, p) with 2 <= p <= 64");
          const std::size_t D = so_dim(static_cast<int>(p));
          if (xi.shape(0) != n || xi.shape(1) != D)
            throw std::invalid_argument("xi must have shape " + shape_text({n, D}));
          std::vector<double> out(n * p * p);
          {
            nb::gil_scoped_release release;
            for (std::size_t k = 0; k < n * p * p; ++k)
              if (!std::isfinite(Q.data()[k])) throw std::invalid_argument("Q is not finite");
            for (std::size_t k = 0; k < n * D; ++k)
              if (!std::isfinite(xi.data()[k])) throw std::invalid_argument("xi is not finite");
            cayley_retract_blocks(Q.data(), xi.data(), out.data(), n, static_cast<int>(p),
                                  so_generators(static_cast<int>(p)));
          }
          return to_numpy(std::move(out), {n, p, p});
        },
        nb::arg("Q"), nb::arg("xi"),
        "Q_k (I + X_k)(I - X_k)^{-1} with X_k = Hat(xi_k / 2): gtsam.SOn.retract per block.");
}
