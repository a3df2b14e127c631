"""The native level solver: Levenberg-Marquardt on SO(p)^n without GTSAM objects.

Each staircase level's problem, min_Q sum kappa ||Q_j P - Q_i P R_ij||^2 (Shonan eq. 44), is
assembled in C++ (:class:`shonan_gtsam._core.LevelSolver`, ``cpp/level_solver.hpp``): the
Jacobians of eq. 47-48 in GTSAM's so(p) basis, the damped normal equations
(J^T W J + B + lambda I) delta = -J^T W e of GTSAM's error 0.5 f on the node graph's block
pattern (B: the exact second-order blocks of :func:`shonan_gtsam.factors.second_order_blocks`),
a sparse Cholesky factorization whose symbolic analysis is done once per (problem, p), and
the Cayley retraction of ``gtsam.SOn``. The SK variant's Karcher-mean prior (Shonan App.
B.2, :class:`shonan_gtsam.factors.KarcherMeanPrior`) adds beta J_K^T J_K with J_K dense
(D x nD): a rank-D update solved by Sherman-Morrison-Woodbury next to the sparse factor.
The loop, its damping and stopping rules are :func:`shonan_gtsam.lm.damped_minimize`, the
same as the GTSAM backend's.
"""
from __future__ import annotations

import weakref

import numpy as np

from . import _core
from .lm import LMSettings, damped_minimize
from .problem import Problem

#: Per problem, the level solver of its latest level (pattern and symbolic factorization
#: kept while the staircase stays at that p; it only climbs, so older levels are released).
_SOLVERS: "weakref.WeakKeyDictionary[Problem, _core.LevelSolver]" = weakref.WeakKeyDictionary()

#: ``linear_solver`` values the native backend accepts: its system is always factored by a
#: sparse Cholesky, with Woodbury for the Karcher rows ("pcg" belongs to the GTSAM backend).
LINEAR_SOLVERS = ("cholesky", "woodbury")


def level_solver(problem: Problem, p: int) -> _core.LevelSolver:
    """The problem's :class:`_core.LevelSolver` at level p, built once while p is unchanged."""
    solver = _SOLVERS.get(problem)
    if solver is None or solver.p != p:
        solver = _core.LevelSolver(problem.edges, problem.rotations, problem.weights,
                                   problem.n, p)
        _SOLVERS[problem] = solver
    return solver


class _LevelModel:
    """A level solver as a model of :func:`shonan_gtsam.lm.damped_minimize` (on arrays)."""

    def __init__(self, solver: _core.LevelSolver, newton: bool):
        self.solver, self.has_curvature = solver, newton

    def error(self, Q: np.ndarray) -> float:
        return 0.5 * self.solver.cost(Q)   # GTSAM's error, as the other backend's rules see it

    def linearize(self, Q: np.ndarray, newton: bool) -> None:
        self.solver.linearize(Q, newton)

    def solve(self, lam: float):
        return self.solver.solve(lam)

    @staticmethod
    def retract(Q: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return _core.cayley_retract(Q, delta)


def optimize(problem: Problem, Q: np.ndarray, settings: LMSettings, *,
             karcher: float | None = None, newton: bool = True, on_iteration=None):
    """LM at level p = Q.shape[-1] from Q (n, p, p). Returns (Q*, iterations).

    ``karcher``: weight beta of the Karcher-mean prior anchored at Q (the SK variant), or
    None. ``newton``: add the exact second-order blocks once steps gain little (damped
    Newton, as the GTSAM backend). ``on_iteration``: see :func:`damped_minimize`.
    """
    if settings.linear_solver not in LINEAR_SOLVERS:
        raise ValueError(f"linear_solver {settings.linear_solver!r} is an option of "
                         f"backend='gtsam'; the native backend takes {LINEAR_SOLVERS}")
    Q = np.ascontiguousarray(Q, dtype=float)
    p = Q.shape[-1]
    solver = level_solver(problem, p)
    solver.set_prior(Q, 0.0 if karcher is None else float(karcher))
    Q, iterations, _ = damped_minimize(_LevelModel(solver, newton), Q, settings, on_iteration, p)
    return Q, iterations
