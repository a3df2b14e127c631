// The one place that knows Python: nanobind bindings of the Eigen-only kernels.
#include <nanobind/eigen/dense.h>
#include <nanobind/eigen/sparse.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/vector.h>

#include "bcd.hpp"
#include "bindings_arrays.hpp"
#include "checks.hpp"
#include "karcher.hpp"
#include "ldlt.hpp"
#include "shonan_factor.hpp"
#include "so.hpp"

namespace nb = nanobind;
using namespace shonan;

void bind_averaging(nb::module_& m);  // cpp/bindings_averaging.cpp
void bind_level(nb::module_& m);      // cpp/bindings_level.cpp
void bind_poses(nb::module_& m);      // cpp/bindings_poses.cpp
void bind_cholesky(nb::module_& m);   // cpp/bindings_cholesky.cpp
void bind_io(nb::module_& m);         // cpp/bindings_io.cpp

namespace {

// Generators are cached per level: the factor callbacks call the kernels millions of times.
const std::vector<Generator>& generators(int p) {
  static std::vector<std::vector<Generator>> cache;
  if (p < 2 || p > 64) throw std::invalid_argument("SO(p) needs 2 <= p <= 64");
  if (static_cast<int>(cache.size()) <= p) cache.resize(p + 1);
  if (cache[p].empty()) cache[p] = so_generators(p);
  return cache[p];
}

using bindings::MatrixArg;
// A stack of n p x p matrices, C-contiguous, block k holding Q_k^T row-major (= Q_k
// column-major).
using StackArg = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;

ConstMatrixMap block(const StackArg& a, std::size_t k) {
  if (k >= a.shape(0)) throw std::out_of_range("index beyond the stack of rotations");
  if (a.shape(1) != a.shape(2)) throw std::invalid_argument("the stack's blocks must be square");
  const auto p = static_cast<Index>(a.shape(1));
  return ConstMatrixMap(a.data() + k * a.shape(1) * a.shape(2), p, p);
}

ConstMatrixMap view(const MatrixArg& a) {
  return ConstMatrixMap(a.data(), static_cast<Index>(a.shape(0)), static_cast<Index>(a.shape(1)));
}

using OutArray = nb::ndarray<double, nb::ndim<2>, nb::f_contig, nb::device::cpu>;

// p of a level, checked (2 <= p <= 64 and 1 <= d <= p) before any buffer is sized by it.
int level(int p, int d) {
  generators(p);
  if (d < 1 || d > p) throw std::invalid_argument("a level needs 1 <= d <= p");
  return p;
}

double* checked(OutArray& a, Index rows, Index cols) {
  if (static_cast<Index>(a.shape(0)) != rows || static_cast<Index>(a.shape(1)) != cols)
    throw std::invalid_argument("buffer has the wrong shape");
  return a.data();
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "Compiled kernels of shonan_gtsam (Eigen only; see cpp/).";
  // Factors cached by gtsam graphs may outlive the interpreter's teardown order.
  nb::set_leak_warnings(false);
  bind_averaging(m);
  bind_level(m);
  bind_poses(m);
  bind_cholesky(m);
  bind_io(m);

  m.def("accurate_sum_of_products", [](const Vector& x, const Vector& y, const Vector& z) {
        if (y.size() != x.size() || z.size() != x.size())
          throw std::invalid_argument("accurate_sum_of_products: x, y, z differ in length");
        const AccurateSum s =
            accurate_sum_of_products(x.data(), y.data(), z.data(), static_cast<long>(x.size()));
        return std::make_tuple(s.value, s.error);
      }, nb::arg("x"), nb::arg("y"), nb::arg("z"),
      "(value, error): sum(x * y * z) in twice the working precision and a rigorous bound "
      "on |sum - value| (cpp/margin.hpp); error is inf when anything overflows.");

  m.def("residual_bound", [](const SparseMatrix& A, const SparseMatrix& L, const Vector& D,
                             bool unit_diagonal, double budget) {
        if (!(budget >= 0.0)) throw std::invalid_argument("budget must be >= 0");
        const ResidualBound r = residual_bound(A, L, D, unit_diagonal, budget);
        return std::make_tuple(r.abs_sum, r.norm1);
      }, nb::arg("A"), nb::arg("L"), nb::arg("D"), nb::arg("unit_diagonal"),
      nb::arg("budget") = 0.0,
      "(s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 for E = A - L D L^T (A symmetric by "
      "its lower triangle, L lower triangular CSC; unit_diagonal: L stores no diagonal).");

  m.def("so_generators", [](int p) {
        std::vector<std::tuple<int, int>> out;
        for (const auto& g : generators(p)) out.emplace_back(g.row, g.col);
        return out;
      }, nb::arg("p"),
      "(row, col) of the +1 entry of each so(p) generator, in GTSAM's Hat order.");

  m.def("polar_rotations3", [](StackArg M) {
        if (M.shape(1) != 3 || M.shape(2) != 3) throw std::invalid_argument("M must be (k, 3, 3)");
        const std::size_t k = M.shape(0);
        std::vector<double> R(9 * k, 0.0);
        std::vector<std::uint8_t> settled(k);
        {
          nb::gil_scoped_release release;
          for (std::size_t b = 0; b < k; ++b)
            settled[b] = polar_rotation3(M.data() + 9 * b, R.data() + 9 * b);
        }
        return nb::make_tuple(bindings::to_numpy(std::move(R), {k, 3, 3}),
                              bindings::to_numpy(std::move(settled), {k}));
      }, nb::arg("M"),
      "(R (k, 3, 3), settled (k,) uint8): the Newton polar factor of each block where it "
      "settles (cpp/so.hpp: the nearest rotation for det M > 0), zeros where it does not.");

  m.def("so_hat", [](const Vector& xi, int p) {
        generators(p);  // checks 2 <= p <= 64
        if (xi.size() != so_dim(p)) throw std::invalid_argument("xi must have p(p-1)/2 entries");
        return so_hat(xi, p);
      }, nb::arg("xi"), nb::arg("p"), "Hat map of so(p) in GTSAM's basis.");

  // The factor callbacks' hot path. A ShonanEdgeKernel holds one measurement; it views
  // Q_i, Q_j from gtsam's SOn.matrix() (column-major already) without copying and writes
  // into buffers shared by the level, whose numpy views Python creates once.
  // Python owns the buffers' memory (numpy arrays convert fastest into gtsam's Jacobians);
  // the C++ object keeps the arrays alive and writes through Eigen maps.
  struct OwnedBuffers : LevelBuffers {
    OwnedBuffers(int p, int d, OutArray e, OutArray Hi, OutArray Hj)
        : LevelBuffers(level(p, d), d, checked(e, p * d, 1), checked(Hi, p * d, so_dim(p)),
                       checked(Hj, p * d, so_dim(p))),
          arrays{e, Hi, Hj} {}
    std::array<OutArray, 3> arrays;
  };
  nb::class_<LevelBuffers>(m, "LevelBuffers",
                           "Error and Jacobian buffers shared by the Shonan factors of a level.");
  nb::class_<OwnedBuffers, LevelBuffers>(m, "NumpyLevelBuffers")
      .def(nb::init<int, int, OutArray, OutArray, OutArray>(), nb::arg("p"), nb::arg("d"),
           nb::arg("e"), nb::arg("Hi"), nb::arg("Hj"),
           "Wrap Fortran-ordered float64 arrays e (p*d, 1), Hi and Hj (p*d, p(p-1)/2).");

  nb::class_<ShonanEdgeKernel>(m, "ShonanEdgeKernel",
                               "Residual vec(Q_j P - Q_i P R_ij) of one edge and its Jacobians.")
      .def("__init__", [](ShonanEdgeKernel* self, const Matrix& Rij,
                          std::shared_ptr<LevelBuffers> buffers) {
             check_finite(Rij.data(), static_cast<std::size_t>(Rij.size()), "R_ij");
             new (self) ShonanEdgeKernel(Rij, std::move(buffers));
           }, nb::arg("Rij"), nb::arg("buffers"))
      .def("error", [](ShonanEdgeKernel& k, MatrixArg Qi, MatrixArg Qj) {
             k.error(view(Qi), view(Qj));
           }, nb::arg("Qi"), nb::arg("Qj"), "Write the error (Shonan eq. 44) into buffers.e.")
      .def("linearize", [](ShonanEdgeKernel& k, MatrixArg Qi, MatrixArg Qj) {
             k.linearize(view(Qi), view(Qj));
           }, nb::arg("Qi"), nb::arg("Qj"),
           "Write the error and H_i, H_j (eq. 47-48) into buffers.e, .Hi, .Hj.")
      .def("linearize_at", [](ShonanEdgeKernel& k, StackArg QT, std::size_t i, std::size_t j) {
             k.linearize(block(QT, i), block(QT, j));
           }, nb::arg("QT"), nb::arg("i"), nb::arg("j"),
           "As linearize, with Q_i, Q_j taken from a stack QT (n, p, p) of transposed "
           "rotations (QT[k] row-major is Q_k column-major): one array argument instead of two.");

  m.def("cayley_local", [](const Matrix& A, bool jacobian) {
        if (A.rows() != A.cols()) throw std::invalid_argument("A must be square");
        Vector c;
        Matrix J;
        cayley_local(A, generators(static_cast<int>(A.rows())), c, jacobian ? &J : nullptr);
        return std::make_tuple(c, J);
      }, nb::arg("A"), nb::arg("jacobian") = true,
      "Cayley chart of SO(p) at I (as gtsam.SOn.Local) and its right-perturbation Jacobian.");

  nb::class_<SparseLDLT>(m, "SparseLDLT",
                         "Sparse LDL^T of a symmetric matrix (lower triangle used), with inertia.")
      .def("__init__", [](SparseLDLT* self, const SparseMatrix& A) {
             check_sparse_matrix(A, "SparseLDLT: A");
             new (self) SparseLDLT(A);
           }, nb::arg("A"))
      .def_prop_ro("ok", &SparseLDLT::ok,
                   "False when a zero or non-finite pivot stopped the factorization.")
      .def_prop_ro("negative_pivots", &SparseLDLT::negative_pivots,
                   "Number of non-positive pivots = number of eigenvalues <= 0.")
      .def_prop_ro("min_pivot", &SparseLDLT::min_pivot)
      .def_prop_ro("error_bound", &SparseLDLT::error_bound,
                   "Bound on ||E||_2 with L D L^T = P A P^T + E (Demmel), for positive pivots.")
      .def("residual_bound", [](const SparseLDLT& f, const SparseMatrix& A, double budget) {
             if (!(budget >= 0.0)) throw std::invalid_argument("budget must be >= 0");
             const ResidualBound r = f.residual_bound(A, budget);
             return std::make_tuple(r.abs_sum, r.norm1);
           }, nb::arg("A"), nb::arg("budget") = 0.0,
           "(s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 >= ||E||_2 for E = P A P^T - "
           "L D L^T (lower triangle of A read), rigorous: evaluated in compensated arithmetic, "
           "or in plain double when that bound stays below ``budget`` (cpp/margin.hpp).")
      .def("solve", [](const SparseLDLT& f, MatrixArg b) {
             // Views b without a copy and hands the solution to numpy without another.
             auto* x = new Matrix(f.solve(view(b)));
             nb::capsule owner(x, [](void* p) noexcept { delete static_cast<Matrix*>(p); });
             const std::size_t shape[2] = {static_cast<std::size_t>(x->rows()),
                                           static_cast<std::size_t>(x->cols())};
             return nb::ndarray<nb::numpy, double, nb::f_contig>(x->data(), 2, shape, owner);
           }, nb::arg("b"), "Solve A x = b for b of shape (n, k).");

  // The sweep loop of block coordinate descent (Eriksson et al.), GIL released.
  using IndexArray = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
  using BlockArray = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
  m.def("bcd_sweeps", [](OutArray Z, IndexArray start, IndexArray neighbour, BlockArray blocks,
                         int sweeps, double seconds) {
        if (std::isnan(seconds)) throw std::invalid_argument("seconds must not be NaN");
        const auto d = static_cast<Index>(blocks.shape(1));
        const auto n = static_cast<Index>(start.shape(0)) - 1;
        const auto nnz = static_cast<std::int64_t>(neighbour.shape(0));
        if (blocks.shape(2) != blocks.shape(1) || neighbour.shape(0) != blocks.shape(0) ||
            n < 1 || d < 1 || start.data()[0] != 0 || start.data()[n] != nnz)
          throw std::invalid_argument("inconsistent block adjacency");
        for (Index k = 0; k < n; ++k)
          if (start.data()[k + 1] < start.data()[k])
            throw std::invalid_argument("block adjacency: start must not decrease");
        for (std::int64_t e = 0; e < nnz; ++e) checked_index(neighbour.data()[e], n, "neighbour");
        Eigen::Map<Matrix> map(checked(Z, n * d, n * d), n * d, n * d);
        const BlockAdjacency W{start.data(), neighbour.data(), blocks.data(), n, d};
        nb::gil_scoped_release release;
        return bcd_sweeps(map, W, sweeps, seconds);
      }, nb::arg("Z"), nb::arg("start"), nb::arg("neighbour"), nb::arg("blocks"),
      nb::arg("sweeps"), nb::arg("seconds") = INFINITY,
      "Sweeps of the BCD block update on Z (dn, dn) Fortran-ordered, in place; returns "
      "tr(W Z). W in CSR blocks: node k's entries start[k]:start[k+1], neighbour j and the "
      "block W_jk (blocks[e] is W_jk^T row-major, i.e. W_jk column-major). No update starts "
      "once `seconds` have passed (<= 0: none; Z stays feasible).");
}
