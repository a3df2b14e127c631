// Bindings of the supernodal Cholesky (cpp/cholesky.hpp) and of the block-sparse matrices it
// factors (cpp/block_sparse.hpp).
#include <nanobind/eigen/dense.h>
#include <nanobind/eigen/sparse.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>

#include <limits>

#include "bindings_arrays.hpp"
#include "bindings_interrupt.hpp"
#include "block_sparse.hpp"
#include "cholesky.hpp"

namespace nb = nanobind;
using namespace shonan;

namespace {

constexpr double kNoDeadline = std::numeric_limits<double>::infinity();

using Cholesky = SupernodalCholesky;
using bindings::MatrixArg;

CholeskyOrdering parse_ordering(const std::string& name) {
  if (name == "auto") return CholeskyOrdering::Auto;
  if (name == "amd") return CholeskyOrdering::AMD;
  if (name == "metis") return CholeskyOrdering::METIS;
  if (name == "dense") return CholeskyOrdering::Dense;
  throw std::invalid_argument("ordering must be 'auto', 'amd', 'metis' or 'dense', got '" + name + "'");
}

const char* ordering_name(CholeskyOrdering ordering) {
  switch (ordering) {
    case CholeskyOrdering::AMD: return "amd";
    case CholeskyOrdering::METIS: return "metis";
    case CholeskyOrdering::Dense: return "dense";
    default: return "auto";
  }
}

template <typename Factor>
bool proven(const Factor& f) { return f.info() == Eigen::Success; }

// nanobind holds the analysis as a shared_ptr to non-const; it is never modified after
// CholeskyAnalysis::analyse.
using AnalysisPtr = std::shared_ptr<CholeskyAnalysis>;
AnalysisPtr held(const std::shared_ptr<const CholeskyAnalysis>& a) { return std::const_pointer_cast<CholeskyAnalysis>(a); }

using bindings::EdgeArray;
using bindings::to_numpy;

// (indptr, indices, data) of a block matrix as numpy arrays: int32 indices where the order
// and the entries fit (scipy's own choice), else int64.
nb::tuple csc_arrays(block_sparse::BlockMatrix&& A) {
  const std::size_t columns = A.indptr.size() - 1, nnz = A.indices.size();
  nb::object data = nb::cast(to_numpy(std::move(A.data), {nnz}));
  if (nnz < static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max())) {
    std::vector<std::int32_t> indptr(A.indptr.begin(), A.indptr.end());
    std::vector<std::int32_t> indices(A.indices.begin(), A.indices.end());
    return nb::make_tuple(to_numpy(std::move(indptr), {columns + 1}),
                          to_numpy(std::move(indices), {nnz}), data);
  }
  return nb::make_tuple(to_numpy(std::move(A.indptr), {columns + 1}),
                        to_numpy(std::move(A.indices), {nnz}), data);
}

template <class Index>
using IndexArray = nb::ndarray<const Index, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

template <class Index>
nb::object diagonal_positions(IndexArray<Index> indptr, IndexArray<Index> indices,
                              std::int64_t n, std::int64_t d) {
  if (n < 0 || d < 1 || indptr.shape(0) != static_cast<std::size_t>(n * d + 1))
    throw std::invalid_argument("indptr must have n d + 1 entries");
  for (std::size_t c = 0; c + 1 < indptr.shape(0); ++c)
    if (indptr.data()[c] > indptr.data()[c + 1] || indptr.data()[c + 1] < 0 ||
        static_cast<std::size_t>(indptr.data()[c + 1]) > indices.shape(0))
      throw std::invalid_argument("indptr must be nondecreasing and within indices");
  const auto n_ = static_cast<std::size_t>(n), d_ = static_cast<std::size_t>(d);
  return nb::cast(to_numpy(block_sparse::diagonal_block_positions(indptr.data(), indices.data(), n, d),
                           {n_, d_, d_}));
}

}  // namespace

// The interface both precisions share: construction (own or shared analysis), factorize,
// positive_definite, structure, solve (double in and out).
template <typename Factor>
nb::class_<Factor> bind_factor(nb::module_& m, const char* name, const char* doc) {
  return nb::class_<Factor>(m, name, doc)
      // Built aside and moved in: an exception (invalid input, Ctrl-C, the deadline) leaves
      // no half-constructed instance (nanobind never destroys one whose __init__ raised).
      .def("__init__", [](Factor* self, const SparseMatrix& A, int block, const std::string& ordering,
                          AnalysisPtr analysis, double deadline) {
             const CholeskyOrdering o = parse_ordering(ordering);
             Factor factor = analysis ? Factor(typename Factor::Analysis(analysis)) : Factor();
             {
               interrupt::PythonHook hook(deadline);
               nb::gil_scoped_release release;
               if (analysis) {
                 factor.factorize(A);
               } else {
                 factor.setBlockSize(block).setOrdering(o);
                 factor.compute(A);
               }
             }
             new (self) Factor(std::move(factor));
           }, nb::arg("A"), nb::kw_only(), nb::arg("block") = 0, nb::arg("ordering") = "auto",
           nb::arg("analysis").none() = nb::none(), nb::arg("deadline") = kNoDeadline,
           "Analyse (unless ``analysis`` is given) and factor A. Signals are checked every few "
           "ms of work (Ctrl-C raises KeyboardInterrupt); at ``deadline`` (a "
           "time.perf_counter() value) DeadlineExceeded (a TimeoutError) is raised.")
      .def_prop_ro("analysis", [](const Factor& f) { return held(f.analysis()); },
                   "The shared symbolic analysis of this factor.")
      .def("factorize", [](Factor& f, const SparseMatrix& A, double deadline) {
             interrupt::PythonHook hook(deadline);
             nb::gil_scoped_release release;
             f.factorize(A);
           }, nb::arg("A"), nb::kw_only(), nb::arg("deadline") = kNoDeadline,
           "Refactor with new values; the pattern of A must lie within the analysed one. "
           "Interruptible as the constructor (a stopped factor is not positive definite).")
      .def_prop_ro("positive_definite", &proven<Factor>,
                   "All pivots positive and finite (in double: A + E is positive definite, "
                   "||E||_2 <= error_bound).")
      .def_prop_ro("ok", &proven<Factor>, "Same as positive_definite.")
      .def_prop_ro("nnz_L", &Factor::nnz_L)
      .def_prop_ro("nnz_A", &Factor::nnz_A, "Entries of the lower triangle of A.")
      .def_prop_ro("fill", &Factor::fill, "nnz(L) / nnz(lower triangle of A).")
      .def_prop_ro("block", &Factor::block_size)
      .def_prop_ro("ordering", [](const Factor& f) { return std::string(ordering_name(f.ordering())); })
      .def_prop_ro("supernodes", &Factor::supernodes)
      .def_prop_ro("permutation", [](const Factor& f) {
             return Eigen::VectorXi(f.permutationPinv().indices());
           }, "perm with (P A P^T) = A[perm][:, perm].")
      .def("solve", [](const Factor& f, MatrixArg b) {
             const auto* data = b.data();
             for (std::size_t k = 0; k < b.size(); ++k)
               if (!std::isfinite(data[k])) throw std::invalid_argument("Cholesky.solve: non-finite b");
             ConstMatrixMap B(data, static_cast<Index>(b.shape(0)), static_cast<Index>(b.shape(1)));
             auto* x = new Matrix(f.solve(B));
             nb::capsule owner(x, [](void* p) noexcept { delete static_cast<Matrix*>(p); });
             const std::size_t shape[2] = {static_cast<std::size_t>(x->rows()),
                                           static_cast<std::size_t>(x->cols())};
             return nb::ndarray<nb::numpy, double, nb::f_contig>(x->data(), 2, shape, owner);
           }, nb::arg("b"), "Solve A x = b for b of shape (n, k), in the factor's precision.");
}

void bind_cholesky(nb::module_& m) {
  interrupt::bind_exceptions(m);
  nb::class_<CholeskyAnalysis>(m, "CholeskyAnalysis",
                               "Symbolic analysis of a pattern (ordering, supernodes), shared by "
                               "every Cholesky made from it; see cholesky_analysis.")
      .def_prop_ro("size", [](const CholeskyAnalysis& a) { return a.N; })
      .def_prop_ro("block", [](const CholeskyAnalysis& a) { return a.block; })
      .def_prop_ro("ordering", [](const CholeskyAnalysis& a) { return std::string(ordering_name(a.ordering)); })
      .def_prop_ro("nnz_L", [](const CholeskyAnalysis& a) { return a.nnz_L; })
      .def_prop_ro("nnz_A", [](const CholeskyAnalysis& a) { return a.nnz_A; }, "Entries of the lower triangle of A.")
      .def_prop_ro("fill", &CholeskyAnalysis::fill, "nnz(L) / nnz(lower triangle of A).")
      .def_prop_ro("flops", [](const CholeskyAnalysis& a) { return a.flops; }, "Predicted flops of one factorization.")
      .def_prop_ro("supernodes", &CholeskyAnalysis::supernodes)
      .def_prop_ro("factor_bytes", &CholeskyAnalysis::factor_bytes,
                   "Bytes one numeric factor keeps (its dense supernodal panels).")
      .def_prop_ro("factorization_bytes", &CholeskyAnalysis::factorization_bytes,
                   "Predicted peak bytes of one factorization: the panels, the update matrices "
                   "alive at once (postorder) and the permuted copy of A.");

  m.def("block_pattern", [](EdgeArray edges, std::int64_t n, std::int64_t d) {
        if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (m, 2)");
        auto A = block_sparse::block_matrix(block_sparse::node_graph(edges.data(), edges.shape(0), n), d);
        std::fill(A.data.begin(), A.data.end(), 1.0);
        return csc_arrays(std::move(A));
      }, nb::arg("edges"), nb::arg("n"), nb::arg("d"),
      "(indptr, indices, data) of the CSC pattern (ones) of the node graph of ``edges`` (m, 2) "
      "on n nodes with full d x d blocks: every edge's (i, j) and (j, i), every node's (c, c); "
      "rows sorted within each column.");
  m.def("block_laplacian", [](EdgeArray edges, bindings::Array3 rotations, bindings::Array1 weights,
                              std::int64_t n) {
        const std::size_t m_ = edges.shape(0);
        if (edges.shape(1) != 2) throw std::invalid_argument("edges must have shape (m, 2)");
        if (rotations.shape(0) != m_ || rotations.shape(1) != rotations.shape(2) ||
            weights.shape(0) != m_)
          throw std::invalid_argument("rotations must be (m, d, d) and weights (m,) for edges (m, 2)");
        const auto d = static_cast<std::int64_t>(rotations.shape(1));
        return csc_arrays(block_sparse::laplacian(edges.data(), rotations.data(), weights.data(),
                                                  m_, n, d));
      }, nb::arg("edges"), nb::arg("rotations"), nb::arg("weights"), nb::arg("n"),
      "(indptr, indices, data) of the connection Laplacian (CSC, symmetric) on the pattern of "
      "block_pattern: L_ii = sum kappa I, L_ij = -kappa R_ij, L_ji = L_ij^T, with zeros stored "
      "where the blocks vanish.");
  m.def("diagonal_block_positions", &diagonal_positions<std::int32_t>, nb::arg("indptr"),
        nb::arg("indices"), nb::arg("n"), nb::arg("d"));
  m.def("diagonal_block_positions", &diagonal_positions<std::int64_t>, nb::arg("indptr"),
        nb::arg("indices"), nb::arg("n"), nb::arg("d"),
        "Positions (n, d, d) in a CSC matrix's data (order n d, rows sorted within each column) "
        "of its diagonal blocks' entries, [c, t, s] for (row c d + t, column c d + s); -1 "
        "where the pattern lacks one.");

  m.def("threads", &thread_count,
        "Threads the Cholesky's large fronts use: SHONAN_GTSAM_THREADS if set (an integer >= 1, "
        "else ValueError), otherwise the CPUs this process may run on.");

  m.def("cholesky_analysis", [](const SparseMatrix& A, int block, const std::string& ordering,
                                 double deadline, std::shared_ptr<CholeskyAnalysis> like) {
          const CholeskyOrdering o = parse_ordering(ordering);
          if (like && block < 1) throw std::invalid_argument("`like` needs a block size >= 1");
          interrupt::PythonHook hook(deadline);
          nb::gil_scoped_release release;
          return held(like ? CholeskyAnalysis::analyse_like(A, block, *like)
                           : CholeskyAnalysis::analyse(A, block, o));
        }, nb::arg("A"), nb::kw_only(), nb::arg("block") = 0, nb::arg("ordering") = "auto",
        nb::arg("deadline") = kNoDeadline, nb::arg("like").none() = nb::none(),
        "Ordering and supernodal symbolic analysis of A's pattern (lower triangle), blocks of "
        "size `block` (0: detected); with ``like`` (an analysis of the same node graph, any "
        "block size) in its node ordering, none computed (``ordering`` unused). Signals are "
        "checked between its steps (not inside AMD or METIS); at ``deadline`` "
        "(time.perf_counter()) DeadlineExceeded is raised.");

  bind_factor<Cholesky>(m, "Cholesky",
                        "Supernodal sparse Cholesky P A P^T = L L^T (lower triangle of A read); "
                        "ordering on the node graph of block size `block` (0: detected), or "
                        "those of a shared `analysis` (no re-ordering).")
      .def_prop_ro("error_bound", [](const Cholesky& f) { return f.error_bound(); },
                   "Bound on ||E||_2 with L L^T = P A P^T + E (Demmel), for a proven factor.")
      .def("matrix_L", &Cholesky::matrixL, "L as a scipy CSC matrix.")
      .def("backward_bound", [](const Cholesky& f) {
             const ResidualBound r = f.backward_bound();
             return std::make_tuple(r.abs_sum, r.norm1);
           },
           "(s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 for E = P A P^T - L L^T, A the "
           "matrix this factor was computed from: Higham's a-priori componentwise bound "
           "|E_ab| <= gamma_{min(r_a, r_b)+1} (|L| |L^T|)_ab (Thm 10.3, r_a the entries of row a "
           "of L), three passes over L (cpp/margin.hpp).")
      .def("residual_bound", [](const Cholesky& f, const SparseMatrix& A, double budget,
                                double deadline) {
             if (!(budget >= 0.0)) throw std::invalid_argument("budget must be >= 0");
             interrupt::PythonHook hook(deadline);
             nb::gil_scoped_release release;
             const ResidualBound r = f.residual_bound(A, budget);
             return std::make_tuple(r.abs_sum, r.norm1);
           }, nb::arg("A"), nb::arg("budget") = 0.0, nb::kw_only(),
           nb::arg("deadline") = kNoDeadline,
           "(s, r) with s >= sum_ab |E_ab| and r >= ||E||_1 >= ||E||_2 for E = P A P^T - "
           "L L^T (lower triangle of A read), rigorous: evaluated in compensated arithmetic, "
           "or in plain double when that bound stays below ``budget`` (cpp/margin.hpp). "
           "Interruptible as the factorization: Ctrl-C raises KeyboardInterrupt, ``deadline`` "
           "(a time.perf_counter() value) DeadlineExceeded.");
  bind_factor<SingleSupernodalCholesky>(
      m, "SingleCholesky",
      "The supernodal Cholesky in single precision (float panels: half the memory and "
      "bandwidth) of the same double A and analysis, for preconditioners and shift-invert "
      "starts: no error bounds, it proves nothing.");
}
