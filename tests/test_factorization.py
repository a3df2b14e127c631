"""The supernodal Cholesky (cpp/cholesky.hpp via shonan_gtsam.factorization) against dense
numpy and Eigen's SparseLDLT: factors, solves, orderings, refactorization, PD decisions near
the boundary, the rounding margin and invalid input."""

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from shonan_gtsam import _core, synthetic
from shonan_gtsam.factorization import ORDERINGS, cholesky


def block_pattern_matrix(n, b, degree, rng, shift=1.0):
    """A symmetric positive definite matrix on a random graph of n nodes with dense b x b
    blocks (diagonally dominant plus ``shift``)."""
    edges = {tuple(sorted(rng.choice(n, 2, replace=False))) for _ in range(degree * n // 2)}
    edges |= {(i, i + 1) for i in range(n - 1)}
    rows, cols, vals = [], [], []
    for i, j in edges:
        block = rng.standard_normal((b, b))
        r, c = np.meshgrid(np.arange(b), np.arange(b), indexing="ij")
        rows += [(i * b + r).ravel(), (j * b + c).ravel()]
        cols += [(j * b + c).ravel(), (i * b + r).ravel()]
        vals += [block.ravel(), block.ravel()]
    A = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n * b, n * b)
    )
    return (A + sp.diags(np.asarray(abs(A).sum(axis=1)).ravel() + shift)).tocsc()


@pytest.mark.parametrize("b", range(1, 11))
@pytest.mark.parametrize("ordering", ORDERINGS)
def test_factor_and_solve_match_dense(b, ordering):
    rng = np.random.default_rng(b)
    A = block_pattern_matrix(25, b, 4, rng)
    factor = cholesky(A, block=b, ordering=ordering)
    assert factor.positive_definite and factor.block == b
    assert ordering == "auto" or factor.ordering == ordering
    L = factor.matrix_L().toarray()
    perm = factor.permutation
    assert sorted(perm) == list(range(A.shape[0]))
    dense = A.toarray()
    np.testing.assert_allclose(L @ L.T, dense[np.ix_(perm, perm)], atol=1e-12 * abs(dense).max())
    assert np.array_equal(L, np.tril(L))
    assert factor.nnz_L == factor.matrix_L().nnz
    assert factor.fill == pytest.approx(factor.nnz_L / sp.tril(A).nnz)
    B = rng.standard_normal((A.shape[0], 3))
    np.testing.assert_allclose(factor.solve(B), np.linalg.solve(dense, B), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        factor.solve(B), _core.SparseLDLT(A).solve(B), rtol=1e-10, atol=1e-12
    )


@pytest.mark.parametrize("d", [2, 3])
def test_block_detected_on_laplacians(d):
    problem, _ = synthetic.random_graph(60, 200, 0.1, d=d, seed=d)
    factor = cholesky(problem.laplacian() + sp.identity(60 * d))
    assert factor.block == d and factor.positive_definite


def test_orderings_agree():
    rng = np.random.default_rng(7)
    A = block_pattern_matrix(300, 3, 3, rng)
    B = rng.standard_normal((A.shape[0], 2))
    factors = {o: cholesky(A, block=3, ordering=o) for o in ORDERINGS}
    for f in factors.values():
        np.testing.assert_allclose(f.solve(B), factors["dense"].solve(B), rtol=1e-10, atol=1e-12)
    assert factors["auto"].ordering in ("amd", "metis")
    assert factors["auto"].nnz_L == factors[factors["auto"].ordering].nnz_L
    assert factors["dense"].nnz_L == A.shape[0] * (A.shape[0] + 1) // 2


def test_dense_fallback_on_a_dense_graph():
    problem, _ = synthetic.random_graph(40, 40 * 39 // 2, 0.1, seed=0)  # complete graph
    factor = cholesky(problem.laplacian() + sp.identity(120))
    assert factor.ordering == "dense" and factor.supernodes == 1 and factor.positive_definite


def test_refactorization_with_new_values():
    rng = np.random.default_rng(3)
    A = block_pattern_matrix(40, 3, 4, rng)
    factor = cholesky(A)
    B = rng.standard_normal((A.shape[0], 1))
    for shift in (0.5, 10.0):
        A2 = A.copy()
        A2.data *= rng.uniform(0.5, 1.5, A2.nnz)  # new values, same pattern
        A2 = ((A2 + A2.T) / 2 + shift * sp.identity(A.shape[0])).tocsc()
        A2 = A2 + sp.diags(np.asarray(abs(A2).sum(axis=1)).ravel())
        factor.factorize(A2)
        assert factor.positive_definite
        np.testing.assert_allclose(factor.solve(B), np.linalg.solve(A2.toarray(), B), rtol=1e-10)
    factor.factorize(sp.identity(A.shape[0], format="csc"))  # a sub-pattern is fine
    np.testing.assert_allclose(factor.solve(B), B)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("ordering", ORDERINGS)
def test_positive_definite_decided_correctly_near_the_boundary(seed, ordering):
    """A - (lambda_min -+ delta) I: proven PD just above the smallest eigenvalue, refused just
    below, as numpy's eigvalsh and SparseLDLT's inertia say."""
    rng = np.random.default_rng(seed)
    A = block_pattern_matrix(30, 3, 4, rng)
    A = (A - sp.diags(np.asarray(abs(A).sum(axis=1)).ravel()) * 0.9).tocsc()  # indefinite-ish
    lowest = np.linalg.eigvalsh(A.toarray())[0]
    identity = sp.identity(A.shape[0], format="csc")
    delta = 1e-8 * abs(A).max()
    above = cholesky(A - (lowest - delta) * identity, block=3, ordering=ordering)
    below = cholesky(A - (lowest + delta) * identity, block=3, ordering=ordering)
    assert above.positive_definite and not below.positive_definite
    assert _core.SparseLDLT(A - (lowest + delta) * identity).negative_pivots == 1
    assert 0 < above.error_bound < delta
    with pytest.raises(RuntimeError):
        below.solve(np.ones((A.shape[0], 1)))


def test_error_bound_bounds_the_backward_error():
    rng = np.random.default_rng(5)
    A = block_pattern_matrix(50, 4, 5, rng)
    factor = cholesky(A)
    L = factor.matrix_L().toarray()
    perm = factor.permutation
    residual = np.linalg.norm(L @ L.T - A.toarray()[np.ix_(perm, perm)], 2)
    assert residual <= factor.error_bound < 1e-10 * abs(A).max()


def test_not_positive_definite_is_a_result_not_an_error():
    A = sp.csc_matrix(np.diag([1.0, -1.0, 2.0]))
    assert not cholesky(A).positive_definite
    assert not cholesky(sp.csc_matrix((3, 3))).positive_definite  # zero matrix


def test_invalid_input_raises():
    A = block_pattern_matrix(10, 2, 3, np.random.default_rng(0))
    bad = A.copy()
    bad.data[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        cholesky(bad)
    bad.data[3] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        cholesky(bad)
    with pytest.raises(ValueError, match="empty"):
        cholesky(sp.csc_matrix((0, 0)))
    with pytest.raises(ValueError, match="square"):
        cholesky(sp.csc_matrix((4, 3)))
    with pytest.raises(ValueError, match="divide"):
        cholesky(A, block=3)
    with pytest.raises(ValueError, match="ordering"):
        cholesky(A, ordering="colamd")
    factor = cholesky(A, block=2)
    with pytest.raises(ValueError, match="rows"):
        factor.solve(np.ones((3, 1)))
    with pytest.raises(ValueError, match="non-finite"):
        factor.solve(np.full((A.shape[0], 1), np.nan))
    with pytest.raises(ValueError, match="pattern"):
        factor.factorize(sp.csc_matrix(np.ones(A.shape)))
    with pytest.raises(ValueError, match="size"):
        factor.factorize(sp.identity(4, format="csc"))
    with pytest.raises(ValueError, match="non-finite"):
        factor.factorize(bad)
    assert not factor.positive_definite
    with pytest.raises(RuntimeError):
        factor.solve(np.ones((A.shape[0], 1)))


def test_factors_sharing_one_analysis_match_fresh_ones_and_survive_a_failed_trial():
    """One symbolic analysis serves every shift of the pattern (no re-ordering), and a factor
    that fails (not positive definite) leaves the proven one made before it intact."""
    from shonan_gtsam.factorization import analyse

    rng = np.random.default_rng(3)
    A = block_pattern_matrix(200, 3, 4, rng)
    analysis = analyse(A, block=3)
    assert analysis.block == 3 and analysis.size == 600
    assert analysis.factor_bytes >= 8 * analysis.nnz_L
    assert analysis.factorization_bytes > analysis.factor_bytes
    B = rng.standard_normal((600, 2))
    proven = cholesky(A, analysis=analysis)
    assert proven.positive_definite and proven.analysis.nnz_L == analysis.nnz_L
    fresh = cholesky(A, block=3)
    np.testing.assert_allclose(proven.solve(B), fresh.solve(B), rtol=1e-12, atol=1e-14)
    assert np.array_equal(proven.permutation, fresh.permutation)
    lowest = np.linalg.eigvalsh(A.toarray())[0]
    failed = cholesky((A - 2 * lowest * sp.identity(600)).tocsc(), analysis=analysis)
    assert not failed.positive_definite
    np.testing.assert_allclose(proven.solve(B), np.linalg.solve(A.toarray(), B), rtol=1e-10)
    # The diagonal blocks of the pattern are dense in the analysis: a matrix with full
    # d x d diagonal blocks (as C - sigma I) factors with the analysis of a diagonal one.
    diagonal = analyse(sp.identity(600, format="csc"), block=3)
    blocks = sp.block_diag([np.full((3, 3), 0.1) + 3 * np.eye(3)] * 200, format="csc")
    assert cholesky(blocks, analysis=diagonal).positive_definite
    with pytest.raises(ValueError, match="outside the analysed pattern"):
        cholesky(A, analysis=diagonal)
    with pytest.raises(ValueError, match="size differs"):
        cholesky(sp.identity(300, format="csc"), analysis=diagonal)
    with pytest.raises(ValueError, match="differs from the analysis"):
        cholesky(blocks, block=2, analysis=diagonal)


def test_the_problem_analyses_its_pattern_once(monkeypatch):
    """Every factorization of a solve (spectral initialization, each level's certificate,
    each trial shift, the tightening step) reuses the problem's one analysis."""
    from shonan_gtsam import factorization, solve

    calls = []
    original = factorization.analyse
    monkeypatch.setattr(
        factorization,
        "analyse",
        lambda *args, **kwargs: calls.append(1) or original(*args, **kwargs),
    )
    problem, _ = synthetic.random_graph(80, 240, 0.3, d=3, seed=2)
    result = solve(problem, method="SL", init="random", seed=1)
    assert len(calls) == 1 and len(result.levels) >= 1
    info = result.factorization
    analysis = problem.cholesky_analysis()
    assert info["eigensolver"] == "direct" and info["ordering"] == analysis.ordering
    assert info["nnz_L"] == analysis.nnz_L
    assert info["fill"] == pytest.approx(analysis.nnz_L / sp.tril(problem.laplacian()).nnz)


@pytest.mark.parametrize("ordering", ["amd", "metis", "dense"])
def test_single_precision_factor(ordering):
    """precision="single": the same double A and analysis, float panels; solves to float
    accuracy (residual ~ u_float cond(A)) for right-hand sides of any magnitude, an
    indefinite matrix not positive definite, no error bounds (it proves nothing), and an
    unknown precision refused."""
    rng = np.random.default_rng(4)
    A = block_pattern_matrix(150, 3, 4, rng)
    double = cholesky(A, block=3, ordering=ordering)
    single = cholesky(A, analysis=double.analysis, precision="single")
    assert isinstance(single, _core.SingleCholesky) and single.positive_definite
    assert single.nnz_L == double.nnz_L and np.array_equal(single.permutation, double.permutation)
    B = rng.standard_normal((A.shape[0], 3))
    exact = np.linalg.solve(A.toarray(), B)
    x = single.solve(B)
    assert x.dtype == np.float64
    assert np.abs(x - exact).max() <= 1e-5 * np.abs(exact).max()
    assert np.abs(x - exact).max() > 1e-12 * np.abs(exact).max()  # float, not double
    for tiny_or_huge in (1e-300, 1e300):  # far outside float's range: scaled
        y = single.solve(tiny_or_huge * B) / tiny_or_huge
        assert np.abs(y - exact).max() <= 1e-5 * np.abs(exact).max()
    assert not any(
        hasattr(single, name)
        for name in ("error_bound", "backward_bound", "residual_bound", "matrix_L")
    )
    lowest = np.linalg.eigvalsh(A.toarray())[0]
    single.factorize((A - 2 * lowest * sp.identity(A.shape[0])).tocsc())
    assert not single.positive_definite
    with pytest.raises(ValueError, match="precision"):
        cholesky(A, precision="half")


@pytest.mark.parametrize("d", [2, 3])
def test_laplacian_and_pattern_assembled_in_blocks_equal_a_dense_assembly(d):
    """cpp/block_sparse.hpp: L_ii = sum kappa I, L_ij = -kappa R_ij, L_ji = L_ij^T with
    repeated (also reversed) edges summed, on the full-block pattern of graph_pattern, rows
    sorted; a node without edges keeps its diagonal block (zeros)."""
    from shonan_gtsam import Problem, so
    from shonan_gtsam.factorization import graph_pattern

    rng = np.random.default_rng(d)
    n = 12
    edges = np.array([(k, k + 1) for k in range(n - 2)] + [(0, 5), (5, 0), (3, 7), (3, 7)])
    R = so.random_rotations(len(edges), d, rng)
    kappa = rng.uniform(0.5, 4.0, len(edges))
    problem = Problem(edges, R, kappa, np.arange(n))
    dense = np.zeros((n * d, n * d))
    for (i, j), Rij, k in zip(edges, R, kappa):
        dense[i * d : (i + 1) * d, j * d : (j + 1) * d] -= k * Rij
        dense[j * d : (j + 1) * d, i * d : (i + 1) * d] -= k * Rij.T
        for v in (i, j):
            dense[v * d : (v + 1) * d, v * d : (v + 1) * d] += k * np.eye(d)
    L = problem.laplacian()
    np.testing.assert_allclose(L.toarray(), dense, rtol=0, atol=1e-14)
    pattern = graph_pattern(edges, n, d)
    nodes = np.zeros((n, n), bool)
    nodes[edges[:, 0], edges[:, 1]] = nodes[edges[:, 1], edges[:, 0]] = True
    nodes |= np.eye(n, dtype=bool)
    np.testing.assert_array_equal(pattern.toarray() != 0, np.kron(nodes, np.ones((d, d))) != 0)
    for M in (L, pattern):
        assert np.array_equal(M.indptr, pattern.indptr) and np.array_equal(
            M.indices, pattern.indices
        )
        assert all((np.diff(M.indices[a:b]) > 0).all() for a, b in zip(M.indptr, M.indptr[1:]))


def test_minus_block_diagonal_changes_values_only_and_falls_back_off_the_pattern():
    from shonan_gtsam.factorization import minus_block_diagonal

    rng = np.random.default_rng(1)
    A = (
        block_pattern_matrix(10, 3, 3, rng) + sp.kron(sp.identity(10), np.full((3, 3), 0.1))
    ).tocsc()
    A.sort_indices()  # full diagonal blocks stored
    blocks = rng.standard_normal((10, 3, 3))
    blocks = blocks + np.swapaxes(blocks, 1, 2)
    expected = A.toarray() - sp.block_diag(list(blocks)).toarray()
    for matrix in (A, A.tocsr()):
        out = minus_block_diagonal(matrix, blocks)
        assert out.format == "csc"
        np.testing.assert_array_equal(out.toarray(), expected)
        assert np.array_equal(out.indices, A.indices)  # the same pattern, values changed
    sparse_diagonal = sp.csc_matrix(np.diag(np.arange(1.0, 31.0)))  # lacks off-diagonal entries
    out = minus_block_diagonal(sparse_diagonal, blocks)
    np.testing.assert_array_equal(
        out.toarray(), sparse_diagonal.toarray() - sp.block_diag(list(blocks)).toarray()
    )
    shift = minus_block_diagonal(sparse_diagonal, np.full((30, 1, 1), 0.5))
    np.testing.assert_array_equal(shift.toarray(), np.diag(np.arange(1.0, 31.0) - 0.5))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="minor page faults: Linux")
def test_a_refactorization_reuses_the_previous_factors_pages():
    """cpp/aligned.hpp keeps freed large buffers (up to 64 MiB) for reuse: factoring a
    matrix again after the previous factor is gone maps almost no new pages for its panels
    and update matrices."""
    import resource

    from shonan_gtsam.factorization import analyse

    rng = np.random.default_rng(3)
    A = block_pattern_matrix(1000, 3, 3, rng)
    analysis = analyse(A, block=3)
    panel_pages = 8 * analysis.nnz_L / 4096
    assert panel_pages > 1000 and analysis.factorization_bytes < 2**26

    def faults_of_one_factorization():
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        factor = cholesky(A, analysis=analysis)
        assert factor.positive_definite
        del factor
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    faults_of_one_factorization()
    assert min(faults_of_one_factorization() for _ in range(3)) < 0.25 * panel_pages
