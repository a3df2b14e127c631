"""Result types shared by every solver: Status, Timings, FactorizationInfo, Report,
PhaseRecord, IterationRecord, LevelRecord, Result, and :func:`classify`, the one place a
solve's status is decided."""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import ClassVar

import gtsam
import numpy as np

from .graph import keys_text, rotations_to_values
from .problem import read_only


class Status(enum.Enum):
    """How a solve ended (after SE-Sync's GlobalOpt / SaddlePoint / EigImprecision / ...)."""

    CERTIFIED = "certified optimum"
    MAX_RANK = "p_max reached without a certificate"
    EIG_IMPRECISE = "eigensolver did not converge; optimality not verified"
    TIME_LIMIT = "time limit reached"
    NOT_TIGHT = "relaxation not tight: rounded cost above the certified lower bound"
    PRECISION_LIMIT = (
        "not certified: the bound's floating-point margin exceeds the tolerance "
        "(no higher rank can lower it)"
    )
    SUBOPTIMAL = "not certified: lambda_min(C) < 0 beyond the tolerance (suboptimal or unconverged)"
    ESTIMATED_OPTIMAL = (
        "lambda_min(C) estimated >= -tol/(d n), not proven: no factorization "
        "(iterative eigensolver)"
    )
    STOPPED = "stopped by a callback"

    @property
    def certified(self) -> bool:
        """True for CERTIFIED only: a proven bound within the tolerance."""
        return self is Status.CERTIFIED


class _Fields(Mapping):
    """A frozen dataclass that also reads as the mapping of its fields (``timings["total"]``,
    ``dict(timings)``, ``timings.get("eig", 0.0)``), the spelling of the dicts it replaces;
    ``_aliases`` maps former keys to fields."""

    _aliases: ClassVar[dict[str, str]] = {}

    def __getitem__(self, name: str):
        name = self._aliases.get(name, name)
        if name not in self._names():
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self):
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def _names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self))  # type: ignore[arg-type]


@dataclass(frozen=True)
class Timings(_Fields):
    """Seconds spent by a solve, the same fields for every method (0 where a method has no
    such phase): ``total`` the whole call; ``init`` the start (spectral, chordal, a
    baseline's own initialization); ``iterations`` the method's iterations (the staircase's
    LM, BD's sweeps, RAveSS's primal-dual steps, IRLS's inner problems); ``eig`` the
    certificates; ``escape`` the staircase's escapes."""

    _aliases: ClassVar[dict[str, str]] = {"lm": "iterations"}

    total: float = 0.0
    init: float = 0.0
    iterations: float = 0.0
    eig: float = 0.0
    escape: float = 0.0


@dataclass(frozen=True)
class FactorizationInfo(_Fields):
    """The certificate's eigensolver path (:func:`shonan_gtsam.factorization.summary`):
    ``eigensolver`` ("direct" or "iterative", "" for a disconnected graph: see each
    component) and, when direct, the ``ordering``, ``nnz_L``, ``nnz_A``, ``fill``
    (nnz(L)/nnz(A), lower triangles) and ``factor_bytes`` of the factorization that every
    certificate of the problem shares (0 / "" when not direct)."""

    eigensolver: str = ""
    ordering: str = ""
    nnz_L: int = 0
    nnz_A: int = 0
    fill: float = 0.0
    factor_bytes: int = 0


class Report:
    """The two reports of every result type (as Ceres' ``Summary::BriefReport`` /
    ``FullReport``): :meth:`brief_report`, one line; :meth:`full_report`, that line followed
    by the per-level (or per-iteration) table, the timings and the factorization.
    ``summary()`` is the former name of :meth:`brief_report`."""

    def brief_report(self) -> str:
        raise NotImplementedError

    def full_report(self) -> str:
        raise NotImplementedError

    def summary(self) -> str:
        return self.brief_report()


@dataclass
class PhaseRecord:
    """A phase of a solve beginning, still running, or ending, for progress reports
    (:mod:`shonan_gtsam.progress`).

    ``phase`` names it ("solve", "component", "setup", "start", "optimize", "rounding",
    "certificate", "escape"), ``detail`` what it works on (e.g. "p = 3"), the same in its
    three events; ``event`` is "begin", "running" (a heartbeat: the phase is still the
    innermost one open) or "end"; ``seconds`` the time since it began; ``outcome`` what it
    found, on "end" only (e.g. the certificate's bound).
    """

    phase: str
    event: str
    seconds: float
    detail: str = ""
    outcome: str = ""


@dataclass
class IterationRecord:
    """One accepted Levenberg-Marquardt step inside a staircase level, for progress reports.

    ``cost`` is the level's objective after the step in the package's convention (f, twice
    GTSAM's error; with a Karcher prior it includes the prior's term), ``decrease`` how much
    the step lowered it, ``lam`` the damping of the accepted step and ``seconds`` the time
    since the level's LM started.
    """

    p: int
    iteration: int
    cost: float
    decrease: float
    lam: float
    seconds: float


@dataclass
class LevelRecord:
    """One step of the Riemannian staircase at level p (a baseline's result has one, at
    p = d). Built as the level runs: the staircase adds the escape's seconds once it is done.

    ``iterations`` counts the method's iterations at this level: LM's steps for the
    staircase and LM, BD's sweeps, RAveSS's primal-dual steps (formerly ``lm_iterations``,
    still readable); ``seconds_lm`` their time.
    """

    p: int
    iterations: int
    cost: float  # f(S) of the lifted solution at this level
    lambda_min: float  # eigensolver's estimate of lambda_min(C) (Shonan eq. 21),
    #                           NaN where no eigenpair was computed (StaircaseOptions.eigenpair)
    lambda_lower: float  # proven lower bound on lambda_min(C), from a positive Cholesky
    #                           of C - sigma I (NaN on the iterative path: nothing proven)
    eig_residual: float  # ||C v - lambda v|| of the computed eigenpair (unit v), or NaN
    seconds_lm: float
    seconds_eig: float
    seconds_escape: float = 0.0

    @property
    def lm_iterations(self) -> int:
        """The former name of :attr:`iterations`."""
        return self.iterations


def meets_tolerance(
    certificate, cost: float, tolerance: float, lower: float, estimate: float = -math.inf
) -> bool:
    """cost - bound <= tolerance, the bound being ``lower`` (proven) where
    ``certificate.proven``, else ``estimate`` (the iterative path's estimated bound)."""
    return cost - (lower if getattr(certificate, "proven", True) else estimate) <= tolerance


def classify(
    certificate,
    cost: float,
    tolerance: float,
    *,
    lower: float,
    estimate: float = -math.inf,
    rounded_cost: float | None = None,
    levels_left: bool | None = None,
    can_escape: bool = True,
    stopped: bool = False,
    out_of_time: bool = False,
) -> Status | None:
    """The status of a solve at a certified point: the one place every method's is decided.

    Parameters
    ----------
    certificate : the point's certificate, duck-typed
        (:class:`shonan_gtsam.certificate.Certificate`): ``proven`` (True if absent),
        ``psd_within_slack`` (C - sigma_0 I >= 0, sigma_0 = -slack / (d n): no escape can
        lower the bound), ``converged`` (its eigensolver), ``trace`` (tr(Lambda) = f(S)) and
        ``margin`` (the proof's rounding allowance).
    cost : f(R) of the best rotations (the result's cost).
    tolerance : the suboptimality tolerance max(rtol f, atol m median(kappa)) of ``cost``.
    lower, estimate : the proven and the estimated lower bound on f*.
    rounded_cost : f(R) of this certificate's own rounding (default ``cost``).
    levels_left : None for a single point (a baseline's result: negative curvature is
        SUBOPTIMAL); for a staircase level, whether a higher level may follow (False: p_max).
    can_escape : at a level below p_max, whether the escape has a direction (the staircase:
        Lanczos converged; the pose staircase: its line search lowered F).
    stopped, out_of_time : a callback asked to stop, the time limit passed (:func:`interrupted`).

    Returns
    -------
    Status or None
        CERTIFIED when the proven bound meets the tolerance; else (:func:`interrupted`)
        STOPPED or TIME_LIMIT; else ESTIMATED_OPTIMAL when the estimated bound (iterative
        path) meets it; where C is PSD within the slack, S solves the relaxation, so no
        higher level can lower the bound: NOT_TIGHT when the rounding is far above tr(Lambda)
        (:func:`_solved_relaxation_status`), else PRECISION_LIMIT (the proof's own margin
        exceeds the tolerance); on the iterative path (no proof, so no margin) NOT_TIGHT
        without that test; with negative curvature: SUBOPTIMAL at a single point
        (EIG_IMPRECISE where an unproven eigensolver did not converge), MAX_RANK at p_max,
        EIG_IMPRECISE without an escape direction, and None where the staircase escapes to
        the next level.
    """
    proven = getattr(certificate, "proven", True)
    if proven and meets_tolerance(certificate, cost, tolerance, lower):
        return Status.CERTIFIED
    status = interrupted(None, stopped=stopped, out_of_time=out_of_time)
    if status is not None:
        return status
    if not proven and meets_tolerance(certificate, cost, tolerance, lower, estimate):
        return Status.ESTIMATED_OPTIMAL
    if certificate.psd_within_slack:
        if not proven:  # on the iterative path psd_within_slack implies converged
            return Status.NOT_TIGHT
        return _solved_relaxation_status(
            cost if rounded_cost is None else rounded_cost, certificate, tolerance
        )
    if levels_left is None:
        return Status.EIG_IMPRECISE if not (proven or certificate.converged) else Status.SUBOPTIMAL
    if not levels_left:
        return Status.MAX_RANK
    return None if can_escape else Status.EIG_IMPRECISE


def _solved_relaxation_status(cost: float, certificate, tolerance: float) -> Status:
    """Why a point whose C is PSD up to the tolerance is not certified: S solves the
    relaxation, so no higher level can lower the bound. Either the rounded cost is far from
    it (NOT_TIGHT), or the floating-point margin of the proof alone exceeds the tolerance.
    f(R) - f(S) at rank d is rounding, up to the relative noise of f or the proof's own
    margin (tr(Lambda) carries errors of u sum(kappa) as the Laplacian does)."""
    rounding_gap = cost - certificate.trace
    noise = max(64 * np.finfo(float).eps * abs(cost), certificate.margin)
    return (
        Status.NOT_TIGHT if rounding_gap > max(0.5 * tolerance, noise) else Status.PRECISION_LIMIT
    )


def interrupted(
    status: Status | None, *, stopped: bool = False, out_of_time: bool = False
) -> Status | None:
    """``status`` of a run that a callback stopped (STOPPED) or that ran out of time
    (TIME_LIMIT), unless it is CERTIFIED: a proven bound within the tolerance stands
    whenever it was reached. ``status`` itself when neither happened."""
    if status is Status.CERTIFIED:
        return status
    if stopped:
        return Status.STOPPED
    return Status.TIME_LIMIT if out_of_time else status


def combine_statuses(statuses, within: bool) -> Status:
    """The status of parts solved apart (connected components, or a problem solved on its
    proof core), judged on the whole: f* is the sum of their optima and the bound the sum of
    their bounds, so the whole is CERTIFIED only when every part's bound is proven and the
    whole's suboptimality is ``within`` its tolerance. Otherwise the first part's status that
    is not CERTIFIED, or PRECISION_LIMIT when each part met its own tolerance but not the
    whole its (a component near f = 0 certified at its absolute floor)."""
    statuses = list(statuses)
    if all(status is Status.CERTIFIED for status in statuses):
        return Status.CERTIFIED if within else Status.PRECISION_LIMIT
    return next(status for status in statuses if status is not Status.CERTIFIED)


def freeze_arrays(result) -> None:
    """Every array field of the frozen dataclass ``result`` made read-only
    (:func:`shonan_gtsam.problem.read_only`: a copy where it, or an array it views, could
    still be written): a result's arrays cannot change after its bound was proven."""
    for name in (f.name for f in fields(result)):
        value = getattr(result, name)
        if isinstance(value, np.ndarray):
            object.__setattr__(result, name, read_only(value))


@dataclass(frozen=True, repr=False)
class Result(Report):
    """Rotations, certificate and timings of a solve, by any method; immutable (derive a
    changed one with ``dataclasses.replace``), built by :meth:`build`.

    Attributes
    ----------
    rotations : (n, d, d) the returned rotations R_i, under ``keys``.
    keys : (n,) int64 keys (NaN rotations at ``isolated_keys``).
    cost : f(R) = sum kappa ||R_j - R_i R_ij||^2 at the returned rotations.
    lower_bound : a proven lower bound on the optimum f*, rounding included
        (:func:`shonan_gtsam.certificate.dual_bound`), so ``suboptimality = cost -
        lower_bound`` bounds f(R) - f*. Without a factorization (the iterative eigensolver)
        nothing is proven: ``lower_bound`` is -inf and ``estimated_lower_bound`` holds the
        estimate tr(Lambda) + d n min(0, lambda_min - residual); on the direct path the two
        are equal.
    lambda_min : the eigensolver's estimate of lambda_min(C) at the last level's point where
        its eigenpair was computed (an escape needed it, or ``eigenpair=True``), else NaN.
    lambda_lower : the proven lower bound on lambda_min(C) (the certificate's shift less its
        rounding; NaN where nothing is proven).
    status : how the solve ended (:func:`classify`); ``certified`` is ``status.certified``.
    p : the last level; method : the method's name; tolerance : the suboptimality tolerance
        max(rtol f, atol m median(kappa)) of ``cost``.
    levels : the :class:`LevelRecord` of every level (a baseline's: one, at p = d).
    timings : :class:`Timings`, the same fields for every method.
    components : one Result per connected component of a disconnected graph.
    isolated_keys : keys without measurements; world_key : the problem's virtual world key
        (priors), R = I there; projection : the largest Frobenius correction of a
        measurement projected to SO(d) (:attr:`Problem.projection`).
    factorization : :class:`FactorizationInfo` of the certificate's eigensolver path (empty
        for a disconnected graph: see each of ``components``).
    """

    rotations: np.ndarray
    keys: np.ndarray
    cost: float
    lower_bound: float
    lambda_min: float
    status: Status
    p: int
    method: str
    tolerance: float
    levels: tuple[LevelRecord, ...] = ()
    timings: Timings = Timings()
    components: tuple[Result, ...] = ()
    isolated_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    world_key: int | None = None
    projection: float = 0.0
    estimated_lower_bound: float = np.nan
    factorization: FactorizationInfo = FactorizationInfo()
    lambda_lower: float = np.nan

    def __post_init__(self):
        freeze_arrays(self)

    @classmethod
    def build(
        cls,
        rotations: np.ndarray,
        keys: np.ndarray,
        *,
        cost: float,
        status: Status,
        lower_bound: float,
        estimated_lower_bound: float,
        lambda_min: float,
        lambda_lower: float,
        tolerance: float,
        method: str,
        levels,
        timings: Timings,
        factorization: FactorizationInfo = FactorizationInfo(),
        components=(),
        isolated_keys=None,
    ) -> Result:
        """The one constructor of every method's result (the staircase, a certified point,
        components assembled): levels and components as tuples, p the last level's (the
        highest component's)."""
        levels, components = tuple(levels), tuple(components)
        p = max(part.p for part in components) if components else levels[-1].p
        return cls(
            rotations=rotations,
            keys=keys,
            cost=float(cost),
            lower_bound=lower_bound,
            lambda_min=lambda_min,
            lambda_lower=lambda_lower,
            status=status,
            p=p,
            method=method,
            tolerance=tolerance,
            levels=levels,
            timings=timings,
            components=components,
            isolated_keys=np.zeros(0, np.int64) if isolated_keys is None else isolated_keys,
            estimated_lower_bound=estimated_lower_bound,
            factorization=factorization,
        )

    @property
    def certified(self) -> bool:
        """Whether ``status`` is CERTIFIED (:attr:`Status.certified`)."""
        return self.status.certified

    @property
    def suboptimality(self) -> float:
        """Proven upper bound on cost - f* (absolute)."""
        return max(0.0, self.cost - self.lower_bound)

    @property
    def relative_suboptimality(self) -> float:
        """suboptimality / |cost| (inf when the cost is 0 and the bound is not)."""
        return relative_suboptimality(self.suboptimality, self.cost)

    @property
    def d(self) -> int:
        return self.rotations.shape[-1]

    def values(self) -> gtsam.Values:
        """``gtsam.Values`` of Rot3 / Rot2 under the user's keys (isolated keys and the
        virtual world key of priors omitted)."""
        solved = ~np.isin(self.keys, self.isolated_keys)
        if self.world_key is not None:
            solved &= self.keys != self.world_key
        return rotations_to_values(self.keys[solved], self.rotations[solved])

    def brief_report(self) -> str:
        """One line: status, cost, proven (or, without a factorization, estimated) bound,
        lambda_min (``lambda_min >= lambda_lower`` where no eigenpair was computed), p, time,
        and the connected components and isolated keys of a disconnected graph."""
        bound = bound_text(self.suboptimality, self.cost, "f")
        if self.lower_bound == -np.inf and np.isfinite(self.estimated_lower_bound):
            bound = (
                f"estimated bound {max(0.0, self.cost - self.estimated_lower_bound):.3g} "
                "(not proven)"
            )
        return (
            f"{self.method}: {self.status.value}; f = {self.cost:.9g}, {bound}, "
            f"{eigenvalue_text(self.lambda_min, self.lambda_lower, '.3g', ' ')}, p = {self.p}, "
            f"{self.timings.total:.3f} s{projection_text(self.projection)}{self._parts_text()}"
        )

    def full_report(self) -> str:
        """:meth:`brief_report`, then one row per level (p, iterations, cost f(S), lambda_min
        or its proven lower bound, seconds of the iterations and of the certificate), the
        timings and the certificate's factorization (as Ceres' ``FullReport``)."""
        rows = levels_table(self.levels, "f(S)")
        timings = timings_text(self.timings)
        info = self.factorization
        factor = (
            f"{info.eigensolver}"
            + (
                f", ordering {info.ordering}, nnz(L) {info.nnz_L}, "
                f"fill {info.fill:.3g}, {info.factor_bytes} bytes"
                if info.eigensolver == "direct"
                else ""
            )
            if info.eigensolver
            else "per component"
        )
        return "\n".join(
            [
                self.brief_report(),
                "levels:",
                *rows,
                f"seconds: {timings}",
                f"certificate's eigensolver: {factor}",
            ]
        )

    def _parts_text(self) -> str:
        """ "; k connected components ..." of a disconnected graph, or ""."""
        text = ""
        if self.components:
            parts = [
                f"{len(part.keys)} keys {_keys_text(part.keys)} ({part.status.name})"
                for part in self.components
            ]
            text += f"; {len(parts)} connected components solved apart: {', '.join(parts)}"
        if len(self.isolated_keys):
            text += (
                f"; {len(self.isolated_keys)} isolated keys without measurements "
                f"{_keys_text(self.isolated_keys)} (NaN rotations)"
            )
        return text

    def __repr__(self) -> str:
        """Short: the scalars, not the arrays."""
        return (
            f"Result(method={self.method!r}, status={self.status.name}, "
            f"cost={float(self.cost):.10g}, suboptimality={float(self.suboptimality):.3g}, "
            f"lambda_min={float(self.lambda_min):.3g}, p={int(self.p)}, "
            f"n={len(self.keys)}, d={self.d}, levels={len(self.levels)}, "
            f"components={len(self.components)}, isolated={len(self.isolated_keys)})"
        )


def levels_table(levels, cost: str) -> list[str]:
    """The rows of a full report's level table: a header, then per level p, iterations, the
    level's cost (column ``cost``), lambda_min or its proven lower bound, and the seconds of
    its iterations, certificates and escape."""
    rows = [
        f"  {'p':>3} {'iterations':>10} {cost:>17} {'lambda_min':>22} "
        f"{'s iterations':>12} {'s certificate':>13} {'s escape':>8}"
    ]
    rows += [
        f"  {r.p:>3d} {r.iterations:>10d} {r.cost:>17.10g} "
        f"{_eigenvalue_cell(r.lambda_min, r.lambda_lower):>22} "
        f"{r.seconds_lm:>12.3f} {r.seconds_eig:>13.3f} {r.seconds_escape:>8.3f}"
        for r in levels
    ]
    return rows


def _eigenvalue_cell(lambda_min: float, lambda_lower: float) -> str:
    """The lambda_min column's cell: the estimate, or ``>=`` its proven lower bound."""
    return eigenvalue_text(lambda_min, lambda_lower).removeprefix("lambda_min").lstrip("=")


def relative_suboptimality(suboptimality: float, cost: float) -> float:
    """suboptimality / |cost| (inf when the cost is 0 and the bound is not)."""
    if cost == 0.0:
        return 0.0 if suboptimality == 0.0 else np.inf
    return suboptimality / abs(cost)


def bound_text(suboptimality: float, cost: float, name: str) -> str:
    """``bound b (r relative)`` of a brief report, the cost called ``name``; when the cost
    is within the bound of 0 the bound is given as absolute: a relative one says nothing
    there (it grows without limit as the cost -> 0)."""
    if suboptimality >= abs(cost):
        relative = f"absolute; {name} is within it of 0"
    else:
        relative = f"{relative_suboptimality(suboptimality, cost):.3g} relative"
    return f"bound {suboptimality:.3g} ({relative})"


def projection_text(projection: float) -> str:
    """The brief report's clause on measurements projected to SO(d) (the largest Frobenius
    correction), or "" where none was."""
    if projection > 0:
        return f"; measurements projected to SO(d), largest correction {projection:.3g}"
    return ""


def timings_text(timings: Timings) -> str:
    """``name seconds, ...`` of every field of ``timings``."""
    return ", ".join(f"{name} {seconds:.3f}" for name, seconds in timings.items())


def eigenvalue_text(
    lambda_min: float, lambda_lower: float, spec: str = "+.3e", space: str = ""
) -> str:
    """``lambda_min=x`` where the eigenpair was computed, else the proven
    ``lambda_min>=lower`` (``lambda_min=nan`` where neither is known), the numbers in
    format ``spec``, ``space`` around the sign."""
    if np.isnan(lambda_min) and not np.isnan(lambda_lower):
        return f"lambda_min{space}>={space}{lambda_lower:{spec}}"
    return f"lambda_min{space}={space}{lambda_min:{spec}}"


def _keys_text(keys: np.ndarray, shown: int = 4) -> str:
    """``[x0, x1, ...]`` with at most ``shown`` keys, gtsam Symbols as GTSAM prints them
    (:func:`shonan_gtsam.graph.key_text`)."""
    return keys_text(keys, shown)
