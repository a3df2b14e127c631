"""The native level solver: Levenberg-Marquardt on SO(p)^n without GTSAM objects.

Each staircase level's problem, min_Q sum kappa ||Q_j P - Q_i P R_ij||^2 (Shonan eq. 44), is
assembled in C++ (:class:`shonan_gtsam._core.LevelSolver`, ``cpp/level_solver.hpp``): the
Jacobians of eq. 47-48 in GTSAM's so(p) basis, the damped normal equations
(J^T W J + B + lambda I) delta = -J^T W e of GTSAM's error 0.5 f on the node graph's block
pattern (B: the exact second-order blocks of :func:`shonan_gtsam.factors.second_order_blocks`),
a sparse Cholesky factorization whose symbolic analysis is done once per (problem, p) (the
problem's own, :meth:`Problem.cholesky_analysis`, where the level's blocks are d x d:
p = d = 3), and the Cayley retraction of ``gtsam.SOn``. Where a factorization is costly the
steps are preconditioned conjugate gradients instead (:func:`pcg_plan`): block-Jacobi where
one factorization would cost more than a few hundred products with the system (dense
random and SfM view graphs), the spectral start's factor of the connection Laplacian at the
first level of d = 3 problems. The SK variant's Karcher-mean prior (Shonan App.
B.2, :class:`shonan_gtsam.factors.KarcherMeanPrior`) adds beta J_K^T J_K with J_K dense
(D x nD): a rank-D update solved by Sherman-Morrison-Woodbury next to the sparse factor.
The loop, its damping and stopping rules are :func:`shonan_gtsam.lm.damped_minimize`, the
same as the GTSAM backend's.
"""

from __future__ import annotations

import weakref

import numpy as np

from . import _core, factorization
from .lm import LMSettings, damped_minimize
from .problem import Problem

#: Per problem, the level solver of its latest level (pattern and symbolic factorization
#: kept while the staircase stays at that p; it only climbs, so older levels are released).
_SOLVERS: weakref.WeakKeyDictionary[Problem, _core.LevelSolver] = weakref.WeakKeyDictionary()

#: ``linear_solver`` values the native backend accepts: ``"cholesky"`` (the sparse Cholesky,
#: with Woodbury for the Karcher rows; ``"woodbury"`` means the same here), ``"pcg"``
#: (preconditioned conjugate gradients on the same system: by the spectral start's Laplacian
#: factor where it fits, else block-Jacobi) and ``"auto"`` (:func:`pcg_plan`); a
#: factorization above the memory budget turns ``"auto"`` into ``"pcg"`` and makes the
#: others raise ``MemoryError`` (:func:`within_budget`).
LINEAR_SOLVERS = ("auto", "cholesky", "woodbury", "pcg")

#: Block-Jacobi PCG stops at ||r|| <= PCG_RTOL ||g||, or after its iteration cap:
#: PCG_MAX_ITERATIONS when asked for, :func:`pcg_plan`'s under ``"auto"``.
PCG_RTOL = 1e-10
PCG_MAX_ITERATIONS = 1000
#: A PCG iteration costs ~3 memory-bound multiply-adds per stored entry of the system, as
#: long as some 64 flops of the factorization's dense kernels (docs/performance.md).
PCG_COST_PER_ENTRY = 64.0
#: Under ``"auto"`` a PCG solve that does not converge may cost at most this fraction of
#: one factorization, and PCG is tried only if that allows PCG_MIN_ITERATIONS iterations.
PCG_BUDGET = 0.1
PCG_MIN_ITERATIONS = 50
#: A solve with a sparse factor costs about as long as this many flops of the factorization
#: per stored entry of the factor (two memory-bound triangular sweeps; docs/performance.md).
SOLVE_COST_PER_ENTRY = 48.0
#: PCG preconditioned by the Laplacian factor stops at ||r|| <= LAPLACIAN_RTOL ||g||: an
#: inexact Newton step with forcing term 1e-6, which LM (stopping at a relative decrease of
#: 1e-6) does not notice: the same LM iterations and certificate as exact steps, with fewer
#: PCG iterations (docs/performance.md).
LAPLACIAN_RTOL = 1e-6
#: Under ``"auto"`` a PCG solve preconditioned by the Laplacian factor that does not converge
#: may cost at most one factorization, and it is tried only if that allows
#: LAPLACIAN_MIN_ITERATIONS iterations.
LAPLACIAN_BUDGET = 1.0
LAPLACIAN_MIN_ITERATIONS = 10


def blocks_are_d_by_d(d: int, p: int) -> bool:
    """Whether level p's system has the connection Laplacian's d x d blocks (tangent
    dimension p(p-1)/2 = d: p = d = 3), so that L's analysis and factor fit it."""
    return p * (p - 1) // 2 == d


def level_solver(problem: Problem, p: int) -> _core.LevelSolver:
    """The problem's :class:`_core.LevelSolver` at level p, built once while p is unchanged,
    on the problem's Cholesky analysis: the same where its blocks are d x d (p = d = 3),
    else its node ordering (no new ordering)."""
    solver = _SOLVERS.get(problem)
    if solver is None or solver.p != p:
        solver = _core.LevelSolver(
            problem.edges,
            problem.rotations,
            problem.weights,
            problem.n,
            p,
            analysis=problem.cholesky_analysis(),
        )
        _SOLVERS[problem] = solver
    return solver


def within_budget(solver: _core.LevelSolver, linear_solver: str, budget: float | None) -> str:
    """The level's ``linear_solver`` under a memory budget (bytes, None: the default of
    :func:`shonan_gtsam.factorization.memory_budget`): itself where its factorization fits
    (``solver.solve_bytes``, predicted by the symbolic analysis of the level's own system),
    else ``"pcg"`` for ``"auto"``, and ``MemoryError`` for ``"cholesky"`` / ``"woodbury"``.

    The system at level p has blocks of D = p(p-1)/2 per node where the certificate's have
    d: (D/d)^2 times the entries, and its factor as much more (D = 10 at p = 5, d = 3), so
    a budget that the certificate fits may not hold the level's.
    """
    if linear_solver == "pcg":
        return linear_solver
    N = solver.n * solver.tangent_dim
    error = factorization.memory_error(
        solver.solve_bytes,
        budget,
        f"the sparse Cholesky of the level-{solver.p} system ({N} x {N}, blocks "
        f"{solver.tangent_dim}{', Woodbury for the Karcher prior' if solver.has_prior else ''})",
        "use linear_solver='pcg' (or 'auto', which then steps by PCG) or a larger memory_budget",
    )
    if error is None:
        return linear_solver
    if linear_solver == "auto":
        return "pcg"
    raise error


def pcg_plan(solver: _core.LevelSolver, linear_solver: str, laplacian=None) -> tuple[int, object]:
    """(cap, preconditioner) of the level's PCG steps: cap 0 for the factorization, the
    preconditioner a Cholesky factor or None (block-Jacobi).

    ``laplacian``: a factor of L - sigma I (sigma <= 0, the spectral start's), used where it
    has the size of the level's system (:func:`blocks_are_d_by_d`). Near a
    consistent configuration, H = J^T W J of GTSAM's error 0.5 f is 2 L in GTSAM's so(3)
    basis: the Jacobian of e_ij = Q_j - Q_i R_ij at Q_j = Q_i R_ij is
    Q_j [w_j - R_ij^T w_i]_x and ||[v]_x||_F^2 = 2 |v|^2 (Shonan eq. 47-48). So the steps are
    PCG by r -> F^-1 r / 2 to LAPLACIAN_RTOL, a few iterations where one factorization
    costs as long as tens of solves with F (docs/performance.md). ``"auto"`` uses it when
    LAPLACIAN_BUDGET of a factorization allows LAPLACIAN_MIN_ITERATIONS (SOLVE_COST_PER_ENTRY
    per entry of F plus PCG_COST_PER_ENTRY per entry of the system), ``"pcg"`` always.

    Otherwise ``"pcg"``: PCG_MAX_ITERATIONS, block-Jacobi. ``"auto"``: PCG_BUDGET times the
    factorization's predicted flops (from the symbolic analysis), in iterations of
    PCG_COST_PER_ENTRY flops per stored entry, when that is at least PCG_MIN_ITERATIONS:
    where fill makes the factorization expensive (dense random graphs), not on SLAM-like
    graphs, where PCG needs hundreds of iterations and the factorization is faster.
    """
    if linear_solver not in ("auto", "pcg"):
        return 0, None
    flops, entries = solver.factor_flops, solver.system_nonzeros
    if laplacian is not None and blocks_are_d_by_d(solver.d, solver.p):
        if linear_solver == "pcg":
            return PCG_MAX_ITERATIONS, laplacian
        cap = int(
            LAPLACIAN_BUDGET
            * flops
            / (SOLVE_COST_PER_ENTRY * laplacian.nnz_L + PCG_COST_PER_ENTRY * entries)
        )
        if cap >= LAPLACIAN_MIN_ITERATIONS:
            return min(cap, PCG_MAX_ITERATIONS), laplacian
    if linear_solver == "pcg":
        return PCG_MAX_ITERATIONS, None
    cap = int(PCG_BUDGET * flops / (PCG_COST_PER_ENTRY * entries))
    return (min(cap, PCG_MAX_ITERATIONS), None) if cap >= PCG_MIN_ITERATIONS else (0, None)


class _LevelModel:
    """A level solver as a model of :func:`shonan_gtsam.lm.damped_minimize` (on arrays).

    With ``pcg_cap`` > 0 the steps come from :meth:`_core.LevelSolver.solve_pcg` capped at
    that many iterations, preconditioned by ``laplacian`` (a factor of L - sigma I, applied
    as F^-1 / 2: :func:`pcg_plan`) or block-Jacobi; ``fallback`` (``"auto"``) factors
    instead from the first PCG solve that does not converge."""

    def __init__(
        self,
        solver: _core.LevelSolver,
        newton: bool,
        pcg_cap: int = 0,
        fallback: bool = False,
        laplacian=None,
    ):
        self.solver, self.has_curvature = solver, newton
        self.pcg_cap, self.fallback, self.laplacian = pcg_cap, fallback, laplacian

    def error(self, Q: np.ndarray) -> float:
        return 0.5 * self.solver.cost(Q)  # GTSAM's error, as the other backend's rules see it

    def linearize(self, Q: np.ndarray, newton: bool) -> None:
        self.solver.linearize(Q, newton)

    def solve(self, lam: float):
        if self.pcg_cap:
            rtol = PCG_RTOL if self.laplacian is None else LAPLACIAN_RTOL
            status, delta, _ = self.solver.solve_pcg(lam, rtol, self.pcg_cap, self.laplacian, 0.5)
            if status != "not converged" or not self.fallback:
                return delta  # None when indefinite: LM raises lambda
            self.pcg_cap = 0
        return self.solver.solve(lam)

    @staticmethod
    def retract(Q: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return _core.cayley_retract(Q, delta)


def optimize(
    problem: Problem,
    Q: np.ndarray,
    settings: LMSettings,
    *,
    karcher: float | None = None,
    newton: bool = True,
    on_iteration=None,
    laplacian=None,
):
    """LM at level p = Q.shape[-1] from Q (n, p, p). Returns (Q*, iterations).

    ``karcher``: weight beta of the Karcher-mean prior anchored at Q (the SK variant), or
    None. ``newton``: add the exact second-order blocks once steps gain little (damped
    Newton, as the GTSAM backend). ``on_iteration``: see :func:`damped_minimize`.
    ``laplacian``: a positive definite factor of L - sigma I (sigma <= 0) that may
    precondition the steps (:func:`pcg_plan`), or None. ``settings.memory_budget`` bounds the
    factorization (:func:`within_budget`).
    """
    if settings.linear_solver not in LINEAR_SOLVERS:
        raise ValueError(
            f"linear_solver must be one of {LINEAR_SOLVERS}, got {settings.linear_solver!r}"
        )
    Q = np.ascontiguousarray(Q, dtype=float)
    p = Q.shape[-1]
    solver = level_solver(problem, p)
    solver.set_prior(Q, 0.0 if karcher is None else float(karcher))
    linear_solver = within_budget(solver, settings.linear_solver, settings.memory_budget)
    cap, preconditioner = pcg_plan(solver, linear_solver, laplacian)
    model = _LevelModel(
        solver, newton, cap, fallback=linear_solver == "auto", laplacian=preconditioner
    )
    Q, iterations, _ = damped_minimize(model, Q, settings, on_iteration, p)
    return Q, iterations
