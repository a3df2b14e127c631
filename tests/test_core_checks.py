"""Issue 17.4: every binding of the compiled core checks its arguments and raises; none may
crash the interpreter (found by ASan/UBSan: heap overflow in the BCD sweep, null-pointer UB
in best_sample and propagate, Eigen assertion aborts in SparseLDLT, UB in so_hat p = 1)."""

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import random_problem
from shonan_gtsam import _core, so
from shonan_gtsam.baselines.bcd import block_adjacency

avg = _core.averaging
ERRORS = (ValueError, IndexError, TypeError)


def _bcd_arguments():
    problem, _ = random_problem(4, 2, 3, 0.1, 0)
    Z = np.asfortranarray(np.eye(12))
    return Z, *block_adjacency(problem)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda Z, s, nb, b: (Z[:6, :6].copy(order="F"), s, nb, b),  # Z of the wrong size
        lambda Z, s, nb, b: (Z, s - 3, nb, b),  # negative starts
        lambda Z, s, nb, b: (Z, s[::-1].copy(), nb, b),  # decreasing starts
        lambda Z, s, nb, b: (Z, s[:1].copy(), nb, b),  # n = 0
        lambda Z, s, nb, b: (Z, s, nb + 100, b),  # neighbours beyond n
        lambda Z, s, nb, b: (Z, s, nb, b[:, :0, :0].copy()),  # d = 0
    ],
)
def test_bcd_sweeps_rejects_inconsistent_input(mutate):
    Z, start, neighbour, blocks = _bcd_arguments()
    with pytest.raises(ERRORS):
        _core.bcd_sweeps(*mutate(Z, start, neighbour, blocks), 1)


def test_checks_raise_what_checks_hpp_promises():
    """cpp/checks.hpp: a malformed argument is a ValueError (std::invalid_argument), an index
    outside its range an IndexError (std::out_of_range), never one for the other."""
    Z, start, neighbour, blocks = _bcd_arguments()
    n = len(start) - 1
    neighbour = neighbour.copy()
    neighbour[0] = n
    with pytest.raises(IndexError, match=rf"neighbour {n} outside \[0, {n}\)") as error:
        _core.bcd_sweeps(Z, start, neighbour, blocks, 1)
    assert not isinstance(error.value, ValueError)
    with pytest.raises(ValueError, match="non-finite entry in column 0") as error:
        _core.SparseLDLT(sp.csc_matrix(np.array([[np.inf, 0.0], [0.0, 1.0]])))
    assert not isinstance(error.value, IndexError)
    with pytest.raises(ValueError, match="quaternions must be finite"):
        avg.mean(
            np.full((1, 4), np.nan),
            np.ones(1),
            avg.Metric.geodesic,
            2,
            avg.Algorithm.manton,
            None,
            1e-9,
            10,
        )


@pytest.mark.parametrize(
    "matrix, message",
    [
        (sp.csc_matrix((0, 0)), "square and non-empty"),
        (sp.csc_matrix(np.ones((2, 3))), "square and non-empty"),
        (
            sp.csc_matrix((np.ones(3), np.array([0, 0, 1]), np.array([0, 2, 3])), shape=(2, 2)),
            "duplicate entries",
        ),
        (sp.csc_matrix(np.array([[1.0, np.nan], [np.nan, 1.0]])), "non-finite"),
        (sp.csc_matrix(np.array([[np.inf, 0.0], [0.0, 1.0]])), "non-finite"),
    ],
)
def test_sparse_ldlt_rejects_bad_matrices(matrix, message):
    if "duplicate" in message:
        assert not matrix.has_canonical_format
    with pytest.raises(ValueError, match=message):
        _core.SparseLDLT(matrix)


def test_sparse_ldlt_never_reports_a_non_finite_pivot_as_ok():
    """Finite entries whose second pivot overflows to -inf: the factorization is not ok."""
    factor = _core.SparseLDLT(sp.csc_matrix(np.array([[1e-300, 1e10], [1e10, 1.0]])))
    assert not factor.ok
    with pytest.raises(RuntimeError, match="factorization failed"):
        factor.solve(np.ones((2, 1)))


def test_so_hat_and_levels_check_p():
    for p in (1, 0, -3, 65):
        with pytest.raises(ValueError, match="2 <= p <= 64"):
            _core.so_hat(np.zeros(0), p)
    with pytest.raises(ValueError):
        _core.NumpyLevelBuffers(-1, 3, *[np.zeros((3, 1), order="F")] * 3)
    with pytest.raises(ValueError):
        _core.NumpyLevelBuffers(3, 4, *[np.zeros((12, 3), order="F")] * 3)


def test_edge_kernel_checks_its_blocks():
    p, d = 4, 3
    e = np.zeros((p * d, 1), order="F")
    Hi, Hj = (np.zeros((p * d, so.dim(p)), order="F") for _ in range(2))
    buffers = _core.NumpyLevelBuffers(p, d, e, Hi, Hj)
    with pytest.raises(ValueError, match="finite"):
        _core.ShonanEdgeKernel(np.full((3, 3), np.nan), buffers)
    kernel = _core.ShonanEdgeKernel(np.eye(3), buffers)
    with pytest.raises(ValueError, match="square"):
        kernel.linearize_at(np.zeros((2, 4, 3)), 0, 1)
    with pytest.raises(IndexError):
        kernel.linearize_at(np.zeros((2, 4, 4)), 0, 2)
    kernel.linearize_at(np.broadcast_to(np.eye(4), (2, 4, 4)).copy(), 0, 1)


def test_averaging_bindings_check_their_input():
    q = np.array([[0.0, 0.0, 0.0, 1.0]])
    edges = np.array([[0, 1]], dtype=np.int64)
    metric, alg = avg.Metric.geodesic, avg.Algorithm.manton
    with pytest.raises(ValueError):
        avg.best_sample(np.zeros((0, 4)), np.zeros(0), metric, 1)
    with pytest.raises(ValueError):
        avg.mean(np.zeros((0, 4)), np.zeros(0), metric, 2, alg, None, 1e-9, 10)
    for n in (0, -1):
        with pytest.raises(ValueError, match="n >= 1"):
            avg.propagate(n, edges, q)
    with pytest.raises(IndexError, match="4294967297"):
        avg.propagate(2, np.array([[0, 2**32 + 1]], dtype=np.int64), q)
    with pytest.raises(ValueError, match="finite"):
        avg.mean(np.full((1, 4), np.nan), np.ones(1), metric, 2, alg, None, 1e-9, 10)
    with pytest.raises(ValueError, match=">= 0"):
        avg.mean(q, -np.ones(1), metric, 2, alg, None, 1e-9, 10)
    with pytest.raises(ValueError, match="non-zero"):
        avg.cost(q, np.ones(1), metric, 2, np.zeros(4))
