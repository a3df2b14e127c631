"""Result types shared by every solver: Status, Timings, FactorizationInfo, Report,
PhaseRecord, IterationRecord, LevelRecord, Result."""
from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import ClassVar

import gtsam
import numpy as np

from .graph import keys_text, rotations_to_values


class Status(enum.Enum):
    """How a solve ended (after SE-Sync's GlobalOpt / SaddlePoint / EigImprecision / ...)."""

    CERTIFIED = "certified optimum"
    MAX_RANK = "p_max reached without a certificate"
    EIG_IMPRECISE = "eigensolver did not converge; optimality not verified"
    TIME_LIMIT = "time limit reached"
    NOT_TIGHT = "relaxation not tight: rounded cost above the certified lower bound"
    PRECISION_LIMIT = ("not certified: the bound's floating-point margin exceeds the tolerance "
                       "(no higher rank can lower it)")
    SUBOPTIMAL = "not certified: lambda_min(C) < 0 beyond the tolerance (suboptimal or unconverged)"
    ESTIMATED_OPTIMAL = ("lambda_min(C) estimated >= -tol/(d n), not proven: no factorization "
                         "(iterative eigensolver)")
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
        return tuple(f.name for f in fields(self))   # type: ignore[arg-type]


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
    """One step of the Riemannian staircase at level p."""

    p: int
    lm_iterations: int
    cost: float               # f(S) of the lifted solution at this level
    lambda_min: float         # eigensolver's estimate of lambda_min(C) (Shonan eq. 21),
    #                           NaN where no eigenpair was computed (StaircaseOptions.eigenpair)
    lambda_lower: float       # proven lower bound on lambda_min(C), from a positive Cholesky
    #                           of C - sigma I (NaN on the iterative path: nothing proven)
    eig_residual: float       # ||C v - lambda v|| of the computed eigenpair (unit v), or NaN
    seconds_lm: float
    seconds_eig: float
    seconds_escape: float = 0.0


@dataclass(repr=False)
class Result:
    """Rotations, certificate and timings of a solve.

    ``cost`` is f(R) = sum kappa ||R_j - R_i R_ij||^2 at the returned rotations;
    ``lower_bound`` a proven lower bound on the optimum f*, rounding included
    (:func:`shonan_gtsam.certificate.dual_bound`); ``suboptimality = cost - lower_bound``
    bounds f(R) - f*. Without a factorization (the iterative eigensolver) nothing is proven:
    ``lower_bound`` is -inf and ``estimated_lower_bound`` holds the estimate
    tr(Lambda) + d n min(0, lambda_min - residual); on the direct path the two are equal.
    ``lambda_min`` is the eigensolver's estimate of lambda_min(C) at the last level's point
    where its eigenpair was computed (an escape needed it, or ``eigenpair=True``), else NaN;
    ``lambda_lower`` is the proven lower bound on it (the certificate's shift less its
    rounding; NaN where nothing is proven).
    ``factorization`` describes the certificate's eigensolver path
    (:func:`shonan_gtsam.factorization.summary`): ``eigensolver`` ("direct" or
    "iterative") and, when direct, the ``ordering``, ``nnz_L``, ``nnz_A``, ``fill``
    (nnz(L)/nnz(A), lower triangles) and ``factor_bytes`` of the factorization that every
    certificate of the problem shares; empty for a disconnected graph (see each of
    ``components``).
    """

    rotations: np.ndarray
    keys: np.ndarray
    cost: float
    lower_bound: float
    lambda_min: float
    certified: bool
    status: Status
    p: int
    method: str
    tolerance: float
    levels: list[LevelRecord] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    components: list["Result"] = field(default_factory=list)   # per connected component
    isolated_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    world_key: int | None = None   # the problem's virtual world key (priors), R = I
    #: Largest Frobenius correction of a measurement projected to SO(d) (Problem.projection).
    projection: float = 0.0
    estimated_lower_bound: float = np.nan
    factorization: dict = field(default_factory=dict)
    lambda_lower: float = np.nan

    @property
    def suboptimality(self) -> float:
        """Proven upper bound on cost - f* (absolute)."""
        return max(0.0, self.cost - self.lower_bound)

    @property
    def relative_suboptimality(self) -> float:
        """suboptimality / |cost| (inf when the cost is 0 and the bound is not)."""
        if self.cost == 0.0:
            return 0.0 if self.suboptimality == 0.0 else np.inf
        return self.suboptimality / abs(self.cost)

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

    def summary(self) -> str:
        """One line: status, cost, proven (or, without a factorization, estimated) bound,
        lambda_min (``lambda_min >= lambda_lower`` where no eigenpair was computed), p, time,
        and the connected components and isolated keys of a disconnected graph."""
        projected = (f"; measurements projected to SO(d), largest correction "
                     f"{self.projection:.3g}" if self.projection > 0 else "")
        bound = f"bound {self.suboptimality:.3g} ({self._relative_text()})"
        if self.lower_bound == -np.inf and np.isfinite(self.estimated_lower_bound):
            bound = (f"estimated bound {max(0.0, self.cost - self.estimated_lower_bound):.3g} "
                     "(not proven)")
        return (f"{self.method}: {self.status.value}; f = {self.cost:.9g}, {bound}, "
                f"{eigenvalue_text(self.lambda_min, self.lambda_lower, '.3g', ' ')}, p = {self.p}, "
                f"{self.timings.get('total', float('nan')):.3f} s{projected}{self._parts_text()}")

    def _relative_text(self) -> str:
        """The relative bound, or why there is none: when f is within the bound of 0 a
        relative bound says nothing (it grows without limit as f -> 0)."""
        if self.suboptimality >= abs(self.cost):
            return "absolute; f is within it of 0"
        return f"{self.relative_suboptimality:.3g} relative"

    def _parts_text(self) -> str:
        """"; k connected components ..." of a disconnected graph, or ""."""
        text = ""
        if self.components:
            parts = [f"{len(part.keys)} keys {_keys_text(part.keys)} ({part.status.name})"
                     for part in self.components]
            text += f"; {len(parts)} connected components solved apart: {', '.join(parts)}"
        if len(self.isolated_keys):
            text += (f"; {len(self.isolated_keys)} isolated keys without measurements "
                     f"{_keys_text(self.isolated_keys)} (NaN rotations)")
        return text

    def __repr__(self) -> str:
        """Short: the scalars, not the arrays."""
        return (f"Result(method={self.method!r}, status={self.status.name}, "
                f"cost={float(self.cost):.10g}, suboptimality={float(self.suboptimality):.3g}, "
                f"lambda_min={float(self.lambda_min):.3g}, p={int(self.p)}, "
                f"n={len(self.keys)}, d={self.d}, levels={len(self.levels)}, "
                f"components={len(self.components)}, isolated={len(self.isolated_keys)})")


def eigenvalue_text(lambda_min: float, lambda_lower: float, spec: str = "+.3e",
                    space: str = "") -> str:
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
