"""Robust rotation averaging with outliers: GNC and IRLS, each inner problem certified.

Both schemes minimize sum kappa_ij rho(r_ij) over the chordal residuals
r_ij = ||R_j - R_i R_ij||_F (so rho(r) = r^2 is the cost f of docs/conventions.md) by a
sequence of weighted least-squares problems: the :class:`Problem` with weights
kappa_ij w_ij, each solved by the Riemannian staircase (SL, from the previous rotations,
:func:`shonan_gtsam.staircase.run`) up to rank d + :data:`INNER_LIFT` and certified like
every other solve: the proof (a positive sparse Cholesky factor of C - sigma I) is made for
every inner problem; one whose relaxation is not tight at that rank is a local solution of
its weighted problem, reported MAX_RANK (not certified), and the scheme goes on from it
(climbing does not help the robust objective, which no inner certificate covers). The
Lanczos eigenpair of C, which the proof never uses, is computed only for the final problem,
which may climb to SL's p_max, and where a certificate's first shift fails
(:func:`shonan_gtsam.certificate.certify`). The loss scale and the inlier threshold are given
in degrees and turned into chordal distances, c = 2 sqrt(2) sin(theta / 2).

- **IRLS** (Holland & Welsch; Chatterjee & Govindu, ICCV 2013, Sec. 4): weights
  w = rho'(r) / r of the residuals of the previous rotations, for :data:`IRLS_LOSSES` (Huber,
  Cauchy, Geman-McClure, L1/2), by default from tangent-space L1 averaging started at the
  spectral estimate (``init="l1"``, :func:`l1_rotations`, Chatterjee & Govindu's first
  stage: outliers that agree with each other, a mirror symmetry or twisted pairs, drag the
  least-squares spectral estimate into a wrong basin of the redescending losses, not the L1
  estimate), else from the spectral (chordal linear) estimate alone (``"spectral"``),
  Hartley et al.'s L1 Weiszfeld averaging (``"weiszfeld"``), a maximum spanning tree by
  kappa (``"tree"``: a tree through an outlier edge misplaces the subtree beyond it) or the
  least-squares problem (``"sl"``); docs/robust.md compares them.
- **GNC** (Yang, Antonante, Tzoumas, Carlone, RA-L 2020, Sec. III and Prop. 3-4) from the
  least-squares problem solved at rank d (``init="sl"``; its optimum where that relaxation
  is tight, a local solution otherwise): truncated least squares, mu from
  c^2 / (2 r_max^2 - c^2) up by :data:`GNC_FACTOR` per step, and Geman-McClure, mu from
  2 r_max^2 / c^2 down by :data:`GNC_FACTOR` to 1, with the closed-form weights of the
  surrogates.

Each loss is one :class:`Loss` of :data:`LOSSES` (rho, the IRLS and fixed-point weights, the
GNC weight and schedule); the options are one :class:`~shonan_gtsam.options.RobustOptions`,
its ``inner`` :class:`~shonan_gtsam.options.SolveOptions` those of every inner staircase.

Weights below :data:`WEIGHT_FLOOR` are raised to it, so every inner problem keeps the input's
edges and connectivity (its certificate is for exactly those weights). After the scheme
converges, the edges with residual angle <= ``inlier_deg`` are the inliers and a last inner
problem is solved and certified, its :class:`Result` is :attr:`RobustResult.final`: with
``final="weighted"`` (the default) the inliers keep the loss's weights at the scheme's
rotations (:func:`fixed_point_weights`): the M-estimate of the loss itself; with
``final="inliers"`` weights kappa on the inliers and kappa * WEIGHT_FLOOR on the outliers
(the rejection step of SfM pipelines; with no outlier found exactly the plain SL problem).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree

from . import _core, factorization, so
from .averaging import multiple as hartley
from .averaging import quaternion
from .averaging.multiple import align, spanning_tree_rotations
from .initialization import spectral_init
from .lm import deadline as deadline_after
from .methods import PRESETS, as_problem
from .options import RobustOptions, SolveOptions, with_keywords
from .problem import Problem
from .result import Report, Result, Status, Timings, freeze_arrays, timings_text
from .staircase import StaircaseOptions, run
from .threads import limited

#: The starts: the spectral (chordal linear) estimate refined by tangent-space L1 averaging
#: (:func:`l1_rotations`), the spectral estimate alone, Hartley's L1 Weiszfeld averaging, a
#: maximum spanning tree by kappa, the plain least-squares problem at rank d.
STARTS = ("l1", "spectral", "weiszfeld", "tree", "sl")
#: The weights of the final inner problem (solve_robust's ``final``).
FINALS = ("weighted", "inliers")
#: Which connected components :func:`solve_robust` solves (``components``).
COMPONENTS = ("each", "largest")
#: Smallest weight of an inner problem (relative to kappa).
WEIGHT_FLOOR = 1e-6
#: The scheme's inner problems climb the staircase to rank d + INNER_LIFT at most; one that is
#: not certified there is a local solution of its weighted problem (status MAX_RANK), which
#: is what IRLS needs: the robust objective is not certified by any inner certificate.
INNER_LIFT = 0
#: :func:`l1_rotations`: at most L1_STEPS reweighted steps, residuals below L1_DELTA radians
#: weighted as at L1_DELTA, stop when no rotation moves by more than L1_TOL radians.
L1_STEPS, L1_DELTA, L1_TOL = 100, 1e-4, 1e-2
#: Eigenvector tolerance of the spectral estimates the schemes start from (the L1 start's
#: input; the first IRLS problem's after the ``"spectral"`` start): the L1 steps and IRLS
#: refine it only to their step tolerances, where LM refines the staircase's start (looser,
#: :data:`shonan_gtsam.initialization.START_TOL`; docs/performance.md).
ESTIMATE_TOL = 1e-4
#: Default seconds of a whole :func:`solve_robust` call (``RobustOptions.time_limit``).
TIME_LIMIT = RobustOptions.time_limit
#: The schemes also stop when the robust loss changes by at most ``step_tol`` times
#: max(|loss|, LOSS_FLOOR sum(kappa) rho(c)): an absolute floor for losses near 0
#: (noiseless data), where a relative change is rounding noise.
LOSS_FLOOR = 1e-9
#: Below this fraction of inlier edges :func:`solve_robust` warns (:class:`LowInlierWarning`).
LOW_INLIER_FRACTION = 0.5
#: [low, high] of ``scale_deg`` and ``inlier_deg`` (degrees): at most a half turn, and at
#: least 1e-12 degrees, the accuracy of the measurements themselves (they are projected onto
#: SO(d) to 1e-14, docs/conventions.md); below it c^2 and c^4 of the weights underflow to 0.
ANGLE_RANGE_DEG = (1e-12, 180.0)


#: The L1/2 weight (c / r)^(3/2) is taken at r >= L_HALF_CAP c (so w <= 1000).
L_HALF_CAP = 1e-2
#: Yang et al.'s mu update factor (RA-L 2020, Sec. V).
GNC_FACTOR = 1.4
_TINY = np.finfo(float).tiny


@dataclass(frozen=True)
class Loss:
    """A robust loss rho of the chordal residual r at scale c, and what its schemes need.

    Attributes
    ----------
    name : its key in :data:`LOSSES`.
    rho : ``rho(r, c)`` per edge (r an array).
    irls : the IRLS weight ``w(r, c) = rho'(r) / r``; None where IRLS does not minimize it.
    fixed_point : rho'(r) / r up to a constant factor (:func:`fixed_point_weights`); the
        IRLS weight where there is one.
    gnc : the weight ``w(r, c, mu)`` of GNC's surrogate at mu (Yang, Antonante, Tzoumas,
        Carlone, RA-L 2020); None where GNC does not minimize it.
    gnc_initial_mu : ``mu_0(r_max, c)``, GNC's first mu.
    gnc_next_mu : ``mu -> mu'``, one step of GNC's schedule.
    gnc_converged : ``(w, mu, settled, tol) -> bool``, whether GNC stops after the inner
        problem with weights w at mu (``settled``: the robust loss changed by at most ``tol``
        relative, :meth:`_Inner.settled`).
    """

    name: str
    rho: Callable
    irls: Callable | None = None
    fixed_point: Callable | None = None
    gnc: Callable | None = None
    gnc_initial_mu: Callable | None = None
    gnc_next_mu: Callable | None = None
    gnc_converged: Callable | None = None

    def __post_init__(self):
        if self.fixed_point is None:
            object.__setattr__(self, "fixed_point", self.irls)

    @property
    def schemes(self) -> tuple[str, ...]:
        """The schemes that minimize it, IRLS first (the default)."""
        return tuple(
            scheme
            for scheme, weight in (("irls", self.irls), ("gnc", self.gnc))
            if weight is not None
        )


def _tls_gnc_weights(r: np.ndarray, c: float, mu: float) -> np.ndarray:
    """1 for r^2 <= mu/(mu+1) c^2, 0 for r^2 >= (mu+1)/mu c^2, c/r sqrt(mu (mu+1)) - mu
    between (Yang et al., Prop. 4)."""
    r2 = r**2
    middle = c / np.sqrt(np.maximum(r2, _TINY)) * math.sqrt(mu * (mu + 1)) - mu
    w = np.where(r2 >= (mu + 1) / mu * c**2, 0.0, middle)
    return np.where(r2 <= mu / (mu + 1) * c**2, 1.0, w)


def _tls_initial_mu(r_max: float, c: float) -> float:
    """c^2 / (2 r_max^2 - c^2), inf when 2 r_max^2 <= c^2 (every residual already inside)."""
    excess = 2 * r_max**2 - c**2
    return c**2 / excess if excess > 0 else math.inf


#: The losses, by name: Huber r^2/2 | c (r - c/2); Cauchy c^2/2 log(1 + r^2/c^2);
#: Geman-McClure c^2 r^2 / (2 (c^2 + r^2)); L1/2 2 c^(3/2) sqrt(r); truncated least squares
#: min(r^2, c^2) (Yang et al. eq. 2). GNC's Geman-McClure surrogate (Prop. 3) has the weight
#: (mu c^2 / (r^2 + mu c^2))^2, mu from 2 r_max^2 / c^2 down by GNC_FACTOR to 1, and stops at
#: mu = 1 once the loss settles; TLS's mu goes up by GNC_FACTOR until the weights are binary
#: (sum w (1 - w) <= tol).
LOSSES = {
    loss.name: loss
    for loss in (
        Loss(
            "huber",
            lambda r, c: np.where(r <= c, r**2 / 2, c * (r - c / 2)),
            irls=lambda r, c: np.minimum(1.0, c / np.maximum(r, _TINY)),
        ),
        Loss(
            "cauchy",
            lambda r, c: c**2 / 2 * np.log1p((r / c) ** 2),
            irls=lambda r, c: 1.0 / (1.0 + (r / c) ** 2),
        ),
        Loss(
            "gm",
            lambda r, c: c**2 * r**2 / (2 * (c**2 + r**2)),
            irls=lambda r, c: c**4 / (c**2 + r**2) ** 2,
            gnc=lambda r, c, mu: (mu * c**2 / (r**2 + mu * c**2)) ** 2,
            gnc_initial_mu=lambda r_max, c: max(1.0, 2 * r_max**2 / c**2),
            gnc_next_mu=lambda mu: max(1.0, mu / GNC_FACTOR),
            gnc_converged=lambda w, mu, settled, tol: mu == 1.0 and settled,
        ),
        Loss(
            "l1/2",
            lambda r, c: 2 * c**1.5 * np.sqrt(r),
            irls=lambda r, c: (c / np.maximum(r, L_HALF_CAP * c)) ** 1.5,
        ),
        Loss(
            "tls",
            lambda r, c: np.minimum(r**2, c**2),
            fixed_point=lambda r, c: (r <= c).astype(float),
            gnc=_tls_gnc_weights,
            gnc_initial_mu=_tls_initial_mu,
            gnc_next_mu=lambda mu: GNC_FACTOR * mu,
            gnc_converged=lambda w, mu, settled, tol: float(np.sum(w * (1 - w))) <= tol,
        ),
    )
}
#: loss -> the schemes that minimize it.
SCHEMES = {name: loss.schemes for name, loss in LOSSES.items()}
IRLS_LOSSES = tuple(name for name, schemes in SCHEMES.items() if "irls" in schemes)
GNC_LOSSES = tuple(name for name, schemes in SCHEMES.items() if "gnc" in schemes)


class LowInlierWarning(UserWarning):
    """Fewer than :data:`LOW_INLIER_FRACTION` of the edges are inliers: the outliers dominate,
    or the measurements do not follow R_ij ~ R_i^T R_j (e.g. COLMAP's cam2_from_cam1 given
    without the transpose). The certificate proves optimality for the data given, not that
    the data follow the convention (docs/conventions.md)."""


def low_inlier_message(inliers: np.ndarray) -> str | None:
    """The :class:`LowInlierWarning` text of an (m,) inlier mask, None at a fraction of at
    least :data:`LOW_INLIER_FRACTION`."""
    fraction = float(np.mean(inliers)) if len(inliers) else 1.0
    if fraction >= LOW_INLIER_FRACTION:
        return None
    return (
        f"only {int(np.sum(inliers))} of {len(inliers)} edges ({100 * fraction:.1f} %) "
        f"are inliers (below {100 * LOW_INLIER_FRACTION:g} %): check the measurement "
        f"convention, R_ij ~ R_i^T R_j (transposed relative rotations, such as COLMAP's "
        f"cam2_from_cam1 given untransposed, give a certified optimum with few inliers)"
    )


def chordal(angle_deg: float) -> float:
    """The chordal distance ||A - I||_F of a rotation by ``angle_deg`` degrees."""
    return 2.0 * math.sqrt(2.0) * math.sin(math.radians(angle_deg) / 2.0)


def residuals(problem: Problem, R: np.ndarray) -> np.ndarray:
    """(m,) chordal residuals r_ij = ||R_j - R_i R_ij||_F of rotations R (n, d, d)."""
    i, j = problem.edges.T
    return np.linalg.norm(R[j] - R[i] @ problem.rotations, axis=(1, 2))


def residual_angles_deg(r: np.ndarray) -> np.ndarray:
    """Rotation angles (degrees) of chordal residuals r: 2 asin(r / sqrt(8))."""
    return np.degrees(2.0 * np.arcsin(np.clip(r / math.sqrt(8.0), 0.0, 1.0)))


def _loss(name: str, scheme: str | None = None) -> Loss:
    """``LOSSES[name]``; ValueError for an unknown loss, or one that ``scheme`` does not
    minimize."""
    if name not in LOSSES:
        raise ValueError(f"unknown loss {name!r}; choose from {list(LOSSES)}")
    loss = LOSSES[name]
    if scheme is not None and scheme not in loss.schemes:
        takes = IRLS_LOSSES if scheme == "irls" else GNC_LOSSES
        raise ValueError(f"{scheme.upper()} takes the losses {list(takes)}, not {name!r}")
    return loss


def loss_values(loss: str, r: np.ndarray, c: float) -> np.ndarray:
    """rho(r) per edge of the loss named ``loss`` (:data:`LOSSES`)."""
    return _loss(loss).rho(np.asarray(r, dtype=float), c)


def irls_weights(loss: str, r: np.ndarray, c: float) -> np.ndarray:
    """IRLS weights w = rho'(r) / r (:attr:`Loss.irls`): huber min(1, c/r); cauchy
    1 / (1 + r^2/c^2); gm c^4 / (c^2 + r^2)^2; l1/2 (c / max(r, L_HALF_CAP c))^(3/2)."""
    weight = _loss(loss, "irls").irls
    assert weight is not None  # _loss checked that IRLS minimizes it
    return weight(np.asarray(r, dtype=float), c)


def fixed_point_weights(loss: str, r: np.ndarray, c: float) -> np.ndarray:
    """rho'(r) / r up to a constant factor (:attr:`Loss.fixed_point`): :func:`irls_weights`,
    and for TLS 1 for r <= c, 0 beyond. Rotations that solve the weighted problem with these
    weights of their own residuals are a stationary point of the robust loss."""
    weight = _loss(loss).fixed_point
    assert weight is not None  # Loss.__post_init__ sets it (to irls where not given)
    return weight(np.asarray(r, dtype=float), c)


def gnc_weights(loss: str, r: np.ndarray, c: float, mu: float) -> np.ndarray:
    """The GNC weights of Yang et al. (RA-L 2020, :attr:`Loss.gnc`): Geman-McClure
    (Prop. 3) (mu c^2 / (r^2 + mu c^2))^2; truncated least squares (Prop. 4) 1 for
    r^2 <= mu/(mu+1) c^2, 0 for r^2 >= (mu+1)/mu c^2, c/r sqrt(mu (mu+1)) - mu between."""
    weight = _loss(loss, "gnc").gnc
    assert weight is not None  # _loss checked that GNC minimizes it
    return weight(np.asarray(r, dtype=float), c, mu)


def gnc_initial_mu(loss: str, r_max: float, c: float) -> float:
    """mu_0 of Yang et al. (:attr:`Loss.gnc_initial_mu`): gm 2 r_max^2 / c^2 (at least 1);
    tls c^2 / (2 r_max^2 - c^2) (inf when 2 r_max^2 <= c^2)."""
    initial_mu = _loss(loss, "gnc").gnc_initial_mu
    assert initial_mu is not None  # every loss GNC minimizes has its schedule
    return initial_mu(r_max, c)


def gnc_next_mu(loss: str, mu: float) -> float:
    """One step of the schedule (:attr:`Loss.gnc_next_mu`): gm mu / 1.4 down to 1; tls
    1.4 mu."""
    next_mu = _loss(loss, "gnc").gnc_next_mu
    assert next_mu is not None  # every loss GNC minimizes has its schedule
    return next_mu(mu)


@dataclass(frozen=True)
class RobustIteration:
    """One inner weighted problem: its GNC mu (None for IRLS), the robust loss
    sum kappa rho(r) and the inlier count at the rotations it returned, its cost f and proven
    suboptimality bound, its status, seconds, and the rank its staircase ended at."""

    mu: float | None
    loss: float
    inliers: int
    cost: float  # f of the inner weighted problem at its solution
    suboptimality: float  # proven bound on cost - optimum of that problem
    status: Status
    seconds: float
    rank: int = 0

    @property
    def certified(self) -> bool:
        """Whether this inner problem's optimum is certified (:attr:`Status.certified`)."""
        return self.status.certified


@dataclass(frozen=True)
class RobustTimings(Timings):
    """:class:`~shonan_gtsam.result.Timings` of :func:`solve_robust`: ``init`` the start,
    ``iterations`` the scheme's inner problems, ``final`` the final inner problem, ``eig``
    and ``escape`` the certificates and escapes of every inner problem (the final one
    included; each summed over the components), ``total`` the whole call."""

    final: float = 0.0


@dataclass(frozen=True, repr=False)
class RobustResult(Report):
    """Rotations of a robust solve, per-edge weights and inlier flags, per-iteration records.

    What is certified: each inner weighted problem whose record says so (its optimum, by
    the proven bound; :attr:`inner_certified`), the final one included (:attr:`certified`).
    What is not: the robust objective sum kappa rho(r), which is not convex; :attr:`loss` is
    its value at the returned rotations (a stationary point of the scheme, not a proven
    minimum).

    Attributes
    ----------
    rotations, keys : as in :class:`Result` (the final inner problem's rotations; NaN for
        keys left unsolved: isolated, or outside the largest component with
        ``components="largest"``); in the world frame (R_world = I) when the problem has
        priors (:attr:`Problem.world`).
    weights : (m,) the scheme's last weights w_ij (the inner weights are kappa w; 0 on the
        edges of unsolved components).
    inliers : (m,) residual angle <= ``inlier_deg`` at the scheme's rotations; the set the
        final problem keeps.
    residuals_deg : (m,) residual angles at the returned rotations (NaN where unsolved).
    loss : sum kappa rho(r) at the returned rotations (the solved edges).
    final : the :class:`Result` of the final inner problem (module docstring); of the
        largest component when there are several.
    method : ``"{scheme}-{loss}"``, e.g. ``"irls-gm"``.
    iterations : one :class:`RobustIteration` per inner problem, the final one last (the
        components' one after another).
    timings : :class:`RobustTimings` (also read as a mapping: ``timings["total"]``).
    components : one :class:`RobustResult` per solved connected component (largest first)
        when the graph has several, else empty.
    """

    rotations: np.ndarray
    keys: np.ndarray
    weights: np.ndarray
    inliers: np.ndarray
    residuals_deg: np.ndarray
    loss: float
    final: Result
    method: str
    iterations: tuple[RobustIteration, ...] = ()
    timings: RobustTimings = field(default_factory=RobustTimings)
    components: tuple[RobustResult, ...] = ()

    def __post_init__(self):
        freeze_arrays(self)

    @property
    def status(self) -> Status:
        """The final inner problem's status (:attr:`Result.status`)."""
        return self.final.status

    @property
    def certified(self) -> bool:
        """Whether the final inner problem's optimum is certified (of every component) and
        that problem has an inlier: with none, every edge has the weight kappa *
        WEIGHT_FLOOR, and its optimum says nothing about the robust problem (its edges'
        final weights are positive: :data:`ANGLE_RANGE_DEG` keeps the loss weights from
        underflowing). The robust objective itself is never certified (class docstring)."""
        if self.components:
            return all(part.certified for part in self.components)
        return self.status.certified and bool(self.inliers.any())

    @property
    def solved(self) -> np.ndarray:
        """(m,) the edges of the solved components (finite residuals)."""
        return np.isfinite(self.residuals_deg)

    @property
    def inner_certified(self) -> int:
        """How many of :attr:`iterations` are certified."""
        return sum(record.certified for record in self.iterations)

    def brief_report(self) -> str:
        """One line: inliers, robust loss, inner problems certified, components, seconds, the
        final inner problem's line, and the :class:`LowInlierWarning` text where it
        applies."""
        final = self.final.brief_report() if self.inliers.any() else "no inliers, not certified"
        low = low_inlier_message(self.inliers[self.solved])
        parts = f", {len(self.components)} components" if self.components else ""
        return (
            f"{self.method}: {int(self.inliers.sum())}/{len(self.inliers)} inliers, robust "
            f"loss {self.loss:.6g} (not certified), {self.inner_certified} of "
            f"{len(self.iterations)} inner problems certified{parts}, "
            f"{self.timings.total:.3f} s; final inner problem: "
            f"{final}" + (f"; warning: {low}" if low else "")
        )

    def full_report(self) -> str:
        """:meth:`brief_report`, then a row per inner problem (mu, robust loss, inliers,
        cost, proven bound, status, rank, seconds) and the timings."""
        rows = [
            f"{'#':>3} {'mu':>9} {'loss':>12} {'inliers':>8} {'cost':>12} {'bound':>9} "
            f"{'status':<17} {'p':>2} {'seconds':>8}"
        ]
        rows += [
            f"{k:>3} {'-' if r.mu is None else format(r.mu, '.3g'):>9} {r.loss:12.6g} "
            f"{r.inliers:8d} {r.cost:12.6g} {r.suboptimality:9.3g} {r.status.name:<17} "
            f"{r.rank:2d} {r.seconds:8.3f}"
            for k, r in enumerate(self.iterations)
        ]
        return "\n".join([self.brief_report(), *rows, f"seconds: {timings_text(self.timings)}"])

    def __repr__(self) -> str:
        """Short: the scalars, not the arrays."""
        return (
            f"RobustResult(method={self.method!r}, status={self.status.name}, "
            f"inliers={int(self.inliers.sum())}/{len(self.inliers)}, "
            f"loss={self.loss:.6g}, iterations={len(self.iterations)}, "
            f"components={len(self.components)})"
        )


def solve_robust(
    problem, options: RobustOptions | None = None, *, progress=None, **keywords
) -> RobustResult:
    """Robust rotation averaging (module docstring), every inner problem certified.

    Parameters
    ----------
    problem : what :func:`shonan_gtsam.solve` takes (read by the same
        :func:`shonan_gtsam.methods.as_problem`): a :class:`Problem`, a
        ``gtsam.NonlinearFactorGraph`` or a list of between (and prior) factors, the path of
        a view graph (1DSfM ``EGs.txt``, relative rotations) or of a g2o / TORO file, or a
        dataset name (``"1dsfm:Madrid_Metropolis"``). With priors (:attr:`Problem.world`) the
        rotations are returned in the world frame.
    options : :class:`~shonan_gtsam.options.RobustOptions`, or None for its defaults.
    progress : ``progress(RobustIteration)`` after each inner problem (the final one too), or
        None.
    **keywords : fields of :class:`~shonan_gtsam.options.RobustOptions`, replacing those of
        ``options``:

        loss : a key of :data:`LOSSES` (``"gm"``: Geman-McClure, the SfM default).
        scheme : ``"irls"`` or ``"gnc"``; default the first of ``SCHEMES[loss]``.
        init : a key of :data:`STARTS`; default ``"l1"`` for IRLS, ``"sl"`` for GNC
            (formerly ``start``, still accepted with a DeprecationWarning).
        scale_deg : the loss scale c of Huber, Cauchy, Geman-McClure and L1/2 (degrees, in
            :data:`ANGLE_RANGE_DEG`).
        inlier_deg : the inlier threshold (degrees, in :data:`ANGLE_RANGE_DEG`); also the
            truncation c of TLS. With no inlier the result is not certified
            (:attr:`RobustResult.certified`).
        final : the weights of the final inner problem (a key of :data:`FINALS`):
            ``"weighted"`` (default) kappa rho'(r)/r on the inliers (the loss's own IRLS
            weights at the scheme's rotations, binary for TLS: the M-estimate, what Theia and
            GLOMAP return), ``"inliers"`` kappa on them (the plain SL problem on them: at 0 %
            outliers the SL optimum). Which is more accurate depends on the inlier noise
            (docs/robust.md).
        max_iterations : limit (>= 1) on the inner problems of the scheme (the final one not
            counted).
        step_tol : (finite, >= 0) IRLS stops when no rotation moves by more than it
            (chordal, up to a global rotation: :func:`rotation_change`) in an iteration, GNC
            when the TLS weights are binary or the GM schedule has reached mu = 1, and both
            when the robust loss changes by less than it relative (with the absolute floor of
            :data:`LOSS_FLOOR`). Formerly ``tol``, still accepted with a DeprecationWarning.
        time_limit : seconds (>= 0) for the whole call (default :data:`TIME_LIMIT`), or
            None. Checked inside every inner staircase's LM and between inner problems: at
            the deadline the scheme stops and the final problem ends at its first LM step,
            with status TIME_LIMIT.
        components : a disconnected graph's connected components (:data:`COMPONENTS`):
            ``"each"`` solved one after another (as Theia; :attr:`RobustResult.components`),
            ``"largest"`` only the one with most cameras (as GLOMAP), the others' rotations
            NaN. Isolated keys are never solved.
        inner : a :class:`~shonan_gtsam.options.SolveOptions` of every inner problem: its
            ``rtol``, ``atol`` (the certificate's tolerance), ``eigensolver``,
            ``memory_budget``, ``backend``, ``linear_solver``, ``karcher``,
            ``max_iterations`` (LM iterations per level), ``p_max`` (the final problem's
            highest level, default SL's), ``reduction`` (for a gtsam graph) and ``threads``.
            Those of its fields that RobustOptions has not (all these but ``max_iterations``)
            are also keywords of their own (``rtol=1e-8``).

    Returns
    -------
    RobustResult

    Warns :class:`LowInlierWarning` when fewer than :data:`LOW_INLIER_FRACTION` of the edges
    are inliers (:func:`low_inlier_message`, also appended to
    :meth:`RobustResult.brief_report`).
    """
    options = _robust_options(options, keywords)
    with limited(options.inner.threads):
        result = _solve_robust(problem, options, progress)
    low = low_inlier_message(result.inliers[result.solved])
    if low:
        warnings.warn(LowInlierWarning(low), stacklevel=2)
    return result


def _solve_robust(problem, options: RobustOptions, progress) -> RobustResult:
    """:func:`solve_robust` with its options checked, under its thread limits."""
    problem = as_problem(problem, reduction=options.inner.reduction, caller="solve_robust")
    clock = time.perf_counter()
    deadline = deadline_after(options.time_limit, clock)
    count, labels = problem.components()
    if count == 1:
        parts = [(np.arange(problem.n), _solve_connected(problem, options, deadline, progress))]
    else:
        sizes = np.bincount(labels)
        order = [k for k in np.argsort(-sizes, kind="stable") if sizes[k] > 1]
        if not order:
            raise ValueError("the graph has no edges")
        parts = [
            (
                np.flatnonzero(labels == k),
                _solve_connected(
                    problem.subproblem(np.flatnonzero(labels == k)), options, deadline, progress
                ),
            )
            for k in (order[:1] if options.components == "largest" else order)
        ]
    return _assemble(problem, parts, count > 1, clock)


#: solve_robust's former keywords -> their RobustOptions fields.
RENAMED = {"start": "init", "tol": "step_tol"}


def _robust_options(options: RobustOptions | None, keywords: dict) -> RobustOptions:
    """``options`` with solve_robust's ``keywords``, validated: the :data:`RENAMED` ones
    under their new names (with a DeprecationWarning; TypeError with the new one as well),
    the fields of
    :class:`~shonan_gtsam.options.SolveOptions` that are not RobustOptions' into ``inner``."""
    for old, new in RENAMED.items():
        if old in keywords:
            if new in keywords:
                raise TypeError(f"solve_robust() got {new} and its former name {old}: give one")
            warnings.warn(  # blamed on solve_robust's caller
                f"solve_robust({old}=...) is now {new}=...", DeprecationWarning, stacklevel=3
            )
            keywords[new] = keywords.pop(old)
    own = {f.name for f in dataclasses.fields(RobustOptions)}
    inner = {
        name: keywords.pop(name)
        for name in list(keywords)
        if name not in own and name in {f.name for f in dataclasses.fields(SolveOptions)}
    }
    if inner:
        base = keywords.get("inner", options.inner if options is not None else SolveOptions())
        keywords["inner"] = dataclasses.replace(base, **inner)
    return with_keywords(options, RobustOptions, keywords, "solve_robust")


def _solve_connected(
    problem: Problem, options: RobustOptions, deadline: float, progress
) -> RobustResult:
    """:func:`solve_robust` on a connected problem, up to the ``deadline``
    (:func:`time.perf_counter`)."""
    clock = time.perf_counter()
    loss, scheme = LOSSES[options.loss], options.effective_scheme
    c = chordal(options.inlier_deg if loss.name == "tls" else options.scale_deg)
    inner = _Inner(
        problem,
        loss,
        c,
        chordal(options.inlier_deg),
        options.inner,
        max(0.0, deadline - clock),
        progress,
    )
    R = _start(problem, options.effective_init, inner)
    started = time.perf_counter()
    step = _irls if scheme == "irls" else _gnc
    R, w = step(
        problem, R, loss, c, inner, options.max_iterations, options.step_tol, options.effective_init
    )
    r = residuals(problem, R)
    inliers = r <= inner.threshold
    kept = (
        np.ones(problem.m) if options.final == "inliers" else fixed_point_weights(loss.name, r, c)
    )
    finishing = time.perf_counter()
    result = inner(np.where(inliers, kept, 0.0), R, final=True)
    r = inner.residuals
    done = time.perf_counter()
    return RobustResult(
        result.rotations,
        problem.keys,
        w,
        inliers,
        residual_angles_deg(r),
        float(problem.weights @ loss.rho(r, c)),
        result,
        f"{scheme}-{loss.name}",
        tuple(inner.records),
        RobustTimings(
            total=done - clock,
            init=started - clock,
            iterations=finishing - started,
            final=done - finishing,
            **inner.seconds,
        ),
    )


def _assemble(problem: Problem, parts: list, disconnected: bool, clock: float) -> RobustResult:
    """The :class:`RobustResult` of the whole problem from (node indices, result) of its
    solved components, largest first (``disconnected``: they are its
    :attr:`~RobustResult.components`), in the world frame of priors, timed from ``clock``."""
    rotations = np.full((problem.n, problem.d, problem.d), np.nan)
    weights, residual = np.zeros(problem.m), np.full(problem.m, np.nan)
    inliers = np.zeros(problem.m, bool)
    for nodes, part in parts:
        rotations[nodes] = part.rotations
        inside = np.zeros(problem.n, bool)
        inside[nodes] = True
        edges = np.flatnonzero(inside[problem.edges].all(axis=1))  # subproblem's edge order
        weights[edges], inliers[edges] = part.weights, part.inliers
        residual[edges] = part.residuals_deg
    if problem.world is not None:
        w = int(np.flatnonzero(problem.keys == problem.world)[0])
        if np.isfinite(rotations[w]).all():
            rotations = so.project_to_rotations(rotations[w].T @ rotations)
    results = [part for _, part in parts]
    phases = {
        name: sum(part.timings[name] for part in results)
        for name in ("init", "iterations", "eig", "escape", "final")
    }
    return RobustResult(
        rotations,
        problem.keys,
        weights,
        inliers,
        residual,
        sum(part.loss for part in results),
        results[0].final,
        results[0].method,
        tuple(record for part in results for record in part.iterations),
        RobustTimings(total=time.perf_counter() - clock, **phases),
        tuple(results) if disconnected else (),
    )


class _Inner:
    """Solves and certifies the inner problems (weights kappa max(w, WEIGHT_FLOOR)) with the
    staircase options of ``inner`` (a :class:`~shonan_gtsam.options.SolveOptions`), and keeps
    a :class:`RobustIteration` of each (passed to ``progress``), and the residuals of the last
    one's rotations."""

    def __init__(
        self,
        problem: Problem,
        loss: Loss,
        c: float,
        threshold: float,
        inner: SolveOptions,
        time_limit: float | None = None,
        progress=None,
    ):
        self.problem, self.loss, self.c, self.threshold = problem, loss, c, threshold
        self.progress = progress
        self.options = StaircaseOptions.from_solve_options(
            dataclasses.replace(inner, method="SL", p_min=problem.d, p_max=problem.d + INNER_LIFT),
            problem.d,
        )
        self.final_p_max = PRESETS["SL"]["p_max"] if inner.p_max is None else inner.p_max
        self.deadline = deadline_after(time_limit)
        self.records: list[RobustIteration] = []
        #: the inner problems' certificates and escapes, summed (RobustTimings)
        self.seconds = {"eig": 0.0, "escape": 0.0}

    @property
    def expired(self) -> bool:
        """Whether the call's deadline has passed."""
        return time.perf_counter() >= self.deadline

    def spectral(self, problem: Problem) -> np.ndarray:
        """The spectral estimate of ``problem`` by the inner eigensolver's path."""
        return spectral_init(
            problem,
            eigensolver=self.options.eigensolver,
            memory_budget=self.options.memory_budget,
            tol=ESTIMATE_TOL,
        )

    def __call__(
        self, w: np.ndarray, R0, mu: float | None = None, *, final: bool = False
    ) -> Result:
        """The SL staircase on weights kappa max(w, WEIGHT_FLOOR) from R0 (None: spectral),
        up to rank d + INNER_LIFT, or for the ``final`` problem to ``final_p_max``, with its
        eigenpair; both stop at the call's deadline. The Lanczos eigenpair of the
        certificate, never part of the proof, is otherwise computed only where the staircase
        needs it (certificate.certify)."""
        began = time.perf_counter()
        p = self.problem
        weighted = p.reweighted(p.weights * np.maximum(w, WEIGHT_FLOOR))
        R0 = self.spectral(weighted) if R0 is None else R0
        options = dataclasses.replace(self.options, eigenpair=final)
        if final:
            options = dataclasses.replace(options, p_max=max(self.final_p_max, p.d))
        result = run(weighted, so.embed(R0, p.d), options, "SL", deadline=self.deadline)
        for name in self.seconds:
            self.seconds[name] += result.timings[name]
        self.residuals = r = residuals(p, result.rotations)
        self.records.append(
            RobustIteration(
                mu,
                float(p.weights @ self.loss.rho(r, self.c)),
                int((r <= self.threshold).sum()),
                result.cost,
                result.suboptimality,
                result.status,
                time.perf_counter() - began,
                result.p,
            )
        )
        if self.progress is not None:
            self.progress(self.records[-1])
        return result

    @property
    def loss_value(self) -> float:
        """The robust loss at the last inner problem's rotations."""
        return self.records[-1].loss

    def settled(self, previous: float, current: float, tol: float) -> bool:
        """|previous - current| <= tol max(|current|, LOSS_FLOOR sum(kappa) rho(c))."""
        scale = (
            LOSS_FLOOR
            * float(np.sum(self.problem.weights))
            * float(self.loss.rho(np.array([self.c]), self.c)[0])
        )
        return abs(previous - current) <= tol * max(abs(current), scale)


def rotation_change(R: np.ndarray, R0: np.ndarray) -> float:
    """max_i ||R_i - G R0_i||_F, G R0 the gauge of R0 nearest R (``averaging.multiple.align``):
    a global rotation of the solution is no change."""
    return float(np.linalg.norm(R - align(R0, R), axis=(1, 2)).max())


def _start(problem: Problem, start: str, inner) -> np.ndarray:
    """The starting rotations (n, d, d)."""
    if start == "spectral":
        return inner.spectral(problem)
    if start == "l1":
        return l1_rotations(problem, inner.spectral(problem), deadline=inner.deadline)
    if start == "weiszfeld":
        return hartley.l1_weiszfeld(problem).rotations
    if start == "tree":
        return _maximum_spanning_tree(problem)
    return inner(np.ones(problem.m), None).rotations  # "sl"


def l1_rotations(
    problem: Problem,
    R: np.ndarray,
    *,
    steps: int = L1_STEPS,
    delta: float = L1_DELTA,
    tol: float = L1_TOL,
    deadline: float = math.inf,
) -> np.ndarray:
    """Tangent-space L1 rotation averaging (Chatterjee & Govindu, ICCV 2013, Sec. 3-4; the
    first stage of Theia's and GLOMAP's averagers) from R (n, 3, 3), by reweighted steps.

    At the current R the world-frame residual of edge (i, j) is b_ij = log(R_i R_ij R_j^T)
    (a rotation vector; 0 for an exact edge), and the update R_i <- exp([x_i]x) R_i makes it
    b_ij + x_i - x_j to first order: b + A x with A the (m, n) incidence matrix (+1 at i,
    -1 at j), the same for the three components. One step minimizes
    sum kappa_ij ||b_ij + x_i - x_j||_2 reweighted at x = 0: weights
    w = kappa / max(theta, delta) (theta = ||b||, the residual angle), x solving
    (A^T W A + eps I) x = -A^T W b (eps = 1e-10 times the mean weighted degree: A^T W b sums
    to 0 over the nodes, so it only fixes the gauge), one sparse Cholesky of a fixed pattern
    per step (:mod:`.factorization`; the Laplacian's values are M w + eps on the diagonal, M
    the fixed assembly map). Stops after ``steps``, when max ||x_i|| <= ``tol``, or at
    ``deadline`` (a :func:`time.perf_counter` value) before the next step. Unlike the
    chordal least-squares estimate it is not dragged by outliers that agree with each other (a
    mirror symmetry, twisted pairs)."""
    n = problem.n
    edges = np.ascontiguousarray(problem.edges, dtype=np.int64)
    kappa = np.ascontiguousarray(problem.weights, dtype=float)
    ridge = 1e-10 * 2 * float(kappa.sum()) / n
    L, assembly, diagonal = _scalar_laplacian_assembly(edges, n)
    factor = None
    measured = np.ascontiguousarray(quaternion.from_rotations(problem.rotations))
    q = np.ascontiguousarray(quaternion.from_rotations(R).T)  # (4, n): rows x, y, z, w
    for _ in range(steps):
        w, rhs = _core.l1_residuals(edges, measured, np.ascontiguousarray(q.T), kappa, delta)
        L.data = assembly @ w
        L.data[diagonal] += ridge
        if factor is None:
            factor = factorization.cholesky(L, block=1)
        else:
            factor.factorize(L)
        x = factor.solve(rhs)
        q = _qmul(_qexp(x), q)
        q /= np.linalg.norm(q, axis=0)
        if np.linalg.norm(x, axis=1).max() <= tol or time.perf_counter() >= deadline:
            break
    return so.project_to_rotations(quaternion.to_rotations(q.T))


def _scalar_laplacian_assembly(edges: np.ndarray, n: int):
    """(L, M, diagonal): the pattern of the weighted graph Laplacian A^T W A of ``edges``
    (CSC, n x n, sorted indices), the sparse map M (nnz x m) with L.data = M w, and the
    positions of the diagonal in L.data."""
    i, j = np.asarray(edges, dtype=np.int64).T
    m = len(i)
    rows, cols = np.r_[i, j, i, j], np.r_[i, j, j, i]
    L = sp.csc_matrix((np.ones(4 * m), (rows, cols)), shape=(n, n))
    L.sum_duplicates()
    L.sort_indices()
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(L.indptr)) * n + L.indices
    where = np.searchsorted(keys, cols * n + rows)
    sign = np.r_[np.ones(2 * m), -np.ones(2 * m)]
    assembly = sp.csr_matrix((sign, (where, np.tile(np.arange(m), 4))), shape=(L.nnz, m))
    diagonal = np.searchsorted(keys, np.arange(n, dtype=np.int64) * (n + 1))
    return L, assembly, diagonal


def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Products p q of unit quaternions stored by component, (4, k): rows x, y, z, w (the
    order of :mod:`.averaging.quaternion`; contiguous rows make this elementwise)."""
    (a, b, c, w), (x, y, z, v) = p, q
    return np.stack(
        [
            w * x + v * a + b * z - c * y,
            w * y + v * b + c * x - a * z,
            w * z + v * c + a * y - b * x,
            w * v - a * x - b * y - c * z,
        ]
    )


def _qexp(x: np.ndarray) -> np.ndarray:
    """Unit quaternions (4, k) of rotation vectors x (k, 3)."""
    half = 0.5 * np.linalg.norm(x, axis=1)
    sinc = np.where(half > 0, np.sin(half) / np.where(half > 0, half, 1), 1.0)
    return np.vstack([0.5 * sinc * x.T, np.cos(half)])


def _maximum_spanning_tree(problem: Problem) -> np.ndarray:
    """Rotations propagated along a maximum spanning tree by kappa (the largest kappa of
    repeated pairs), from the node with most tree neighbours."""
    i, j = np.sort(problem.edges, axis=1).T
    order = np.argsort(-problem.weights, kind="stable")  # keep the heaviest of repeated pairs
    pair = i[order] * problem.n + j[order]
    _, first = np.unique(pair, return_index=True)
    keep = order[first]
    # minimum_spanning_tree of (max kappa + 1 - kappa) > 0 maximizes the sum of kappa
    cost = problem.weights.max() + 1.0 - problem.weights[keep]
    tree = minimum_spanning_tree(
        coo_matrix((cost, (i[keep], j[keep])), shape=(problem.n, problem.n))
    ).tocoo()
    lookup = dict(zip((i[keep] * problem.n + j[keep]).tolist(), keep.tolist()))
    edges = np.sort(np.stack([tree.row, tree.col], 1), axis=1)
    chosen = np.array([lookup[a * problem.n + b] for a, b in edges.tolist()], dtype=np.int64)
    sub = Problem(
        problem.edges[chosen], problem.rotations[chosen], problem.weights[chosen], problem.keys
    )
    return spanning_tree_rotations(sub)


def _irls(problem, R, loss, c, inner, max_iterations, tol, start):
    """IRLS: weights of the residuals of R, the weighted problem solved, repeated. After the
    ``"spectral"`` start the first weighted problem starts from its own spectral estimate
    (its weights differ most from those the unweighted estimate was found with), every other
    from the previous rotations."""
    w = loss.irls(residuals(problem, R), c)
    previous = math.inf
    for iteration in range(max_iterations):
        R_next = inner(w, None if iteration == 0 and start == "spectral" else R).rotations
        moved = rotation_change(R_next, R)
        R = R_next
        w = loss.irls(inner.residuals, c)
        current = inner.loss_value
        if moved <= tol or inner.settled(previous, current, tol) or inner.expired:
            break
        previous = current
    return R, w


def _gnc(problem, R, loss, c, inner, max_iterations, tol, start=None):
    """GNC: weights of the surrogate at mu, the weighted problem solved, mu updated."""
    r = residuals(problem, R)
    mu = loss.gnc_initial_mu(float(r.max()), c)
    w = np.ones(problem.m)
    if not math.isfinite(mu):
        return R, w
    previous = math.inf
    for _ in range(max_iterations):
        w = loss.gnc(r, c, mu)
        R = inner(w, R, mu).rotations
        r = inner.residuals
        current = inner.loss_value
        if loss.gnc_converged(w, mu, inner.settled(previous, current, tol), tol) or inner.expired:
            break
        previous = current
        mu = loss.gnc_next_mu(mu)
    return R, w
