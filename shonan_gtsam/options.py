"""The options of every entry point, each written once and validated in one place.

:class:`SolveOptions` (:func:`shonan_gtsam.solve`), :class:`RobustOptions`
(:func:`shonan_gtsam.robust.solve_robust`, its inner problems a :class:`SolveOptions`) and
:class:`PoseOptions` (:func:`shonan_gtsam.poses.solve_poses`) are frozen dataclasses: an entry
point takes one of them, or its fields as keywords (``solve(problem, method="SA")`` is
``solve(problem, SolveOptions(method="SA"))``), and keywords given with an options object
replace its fields. The same name means the same thing everywhere: ``init`` the start,
``rtol`` / ``atol`` the certificate's tolerance (:func:`tolerance_check`), ``time_limit``
seconds for the whole call (None: no limit), ``max_iterations`` the iterations of the method's
outer loop, ``threads`` the C++ kernels' threads (BLAS runs on one: :mod:`shonan_gtsam.threads`).
Callbacks (``progress``, ``on_iteration``, ``on_phase``) are not options: they are keywords of
the entry points.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

from .method_registry import METHODS, STAIRCASE_OPTIONS

__all__ = [
    "SolveOptions",
    "RobustOptions",
    "PoseOptions",
    "with_keywords",
    "tolerance_check",
    "check_levels",
    "check_level",
    "check_time_limit",
]


def tolerance_check(rtol, atol) -> None:
    """ValueError unless rtol and atol are finite reals >= 0 (the suboptimality tolerance
    max(rtol f, atol m median(kappa)), :func:`shonan_gtsam.certificate.tolerance`)."""
    if not (
        _is_real(rtol)
        and _is_real(atol)
        and math.isfinite(rtol)
        and math.isfinite(atol)
        and rtol >= 0
        and atol >= 0
    ):
        raise ValueError(f"rtol and atol must be finite and >= 0, got rtol={rtol}, atol={atol}")


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def check_time_limit(time_limit) -> None:
    """ValueError unless ``time_limit`` is None (no limit) or seconds >= 0 (inf included)."""
    if time_limit is not None and not (
        _is_real(time_limit) and time_limit >= 0 and not math.isnan(time_limit)
    ):
        raise ValueError(f"time_limit must be None or >= 0 seconds, got {time_limit!r}")


def _check_count(name: str, value, low: int = 1, optional: bool = True) -> None:
    if value is None and optional:
        return
    if not _is_int(value) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_choice(name: str, value, choices, optional: bool = True) -> None:
    if value is None and optional:
        return
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")


def check_reduction(reduction) -> None:
    """ValueError unless ``reduction`` is None or ``"trace"`` (how a gtsam graph's noise
    models become kappa, :meth:`shonan_gtsam.problem.Problem.from_graph`)."""
    if reduction not in (None, "trace"):
        raise ValueError(f"reduction must be None or 'trace', got {reduction!r}")


@dataclass(frozen=True)
class SolveOptions:
    """Options of :func:`shonan_gtsam.solve`; None means the method's default.

    Attributes
    ----------
    method : a key of :data:`shonan_gtsam.method_registry.METHODS` (a staircase preset of
        :data:`shonan_gtsam.methods.PRESETS` or a baseline of
        :data:`shonan_gtsam.methods.BASELINES`); each takes only some options (its entry).
    init : None (the method's default: spectral for the staircase and LM), ``"spectral"``
        (eigenvectors of the connection Laplacian, rounded), ``"chordal"`` (the anchored
        chordal relaxation refined to those eigenvectors with its one factorization,
        :func:`shonan_gtsam.initialization.chordal_start`), ``"random"`` (Haar-random,
        seeded by ``seed``; at p_min for the staircase), an (n, d, d) array of rotations in
        index order, or ``gtsam.Values`` of Rot2/Rot3 or Pose2/Pose3 (their rotations) under
        the keys. A method without a start (C-RAveSS, RAveSS, govindu, chordal-linear)
        raises if one is given.
    seed : seed of the random start.
    anchor : the gauge (a key, or a ``gtsam.Symbol``). The cost is invariant under
        R_i -> G R_i (one G per connected component); with ``anchor=KEY`` the returned
        rotations are in the frame of that key: R_KEY = I (on its component), as SE-Sync
        reports them. By default the problem's world key when it has one (prior factors),
        otherwise the gauge the solver found (arbitrary).
    p_min, p_max : the staircase's lowest and highest level (integers >= d; a preset's
        values by default).
    rtol, atol : the suboptimality tolerance max(rtol f, atol m median(kappa)) of every
        method: certified means cost - bound <= it; atol = 1e-14 is the double-precision
        floor (docs/certification.md), 0 for a purely relative tolerance.
    time_limit : seconds for the whole call, every connected component included (None: no
        limit); for the methods that take it (the staircase, BD, RAveSS). The staircase's
        counts the spectral start and is checked inside LM: a run past it certifies its
        last point without an eigenpair and ends with TIME_LIMIT unless that certifies.
    linear_solver, karcher, backend : staircase options
        (:class:`shonan_gtsam.staircase.StaircaseOptions`); ``backend`` is ``"native"`` (the
        default: each level solved in C++) or ``"gtsam"`` (GTSAM's linearization of the
        Shonan factors).
    max_iterations : LM iterations per level (the staircase, LM) or the baseline's
        iterations (RAveSS's steps, BD's, block-jacobi's and l1-weiszfeld's sweeps).
    eigensolver, memory_budget : the path of the spectral start and of every certificate,
        ``"auto"`` (default: the sparse Cholesky, proven, when its predicted memory fits
        ``memory_budget`` bytes, by default half the available memory; else LOBPCG),
        ``"direct"`` or ``"iterative"`` (LOBPCG: estimated, status ``ESTIMATED_OPTIMAL``
        at best, never certified). ``MemoryError`` names the bytes needed when the path
        cannot fit. Staircase presets only.
    reduction : for a gtsam graph or list of factors (:meth:`Problem.from_graph`): None
        (anisotropic rotation noise is an error) or ``"trace"`` (kappa = r / tr(Sigma_rot)).
    eigenpair : True computes the certificate's eigenpair at every level
        (``Result.lambda_min`` reported); by default only where an escape uses it, and
        ``Result.lambda_lower`` (proven) bounds lambda_min elsewhere. Staircase presets
        only; the baselines' certificate always computes it.
    threads : threads of the C++ kernels for the call (BLAS runs on one thread whatever
        it is, :func:`shonan_gtsam.threads.limited`); None: the kernels'
        default (``SHONAN_GTSAM_THREADS``, else the CPUs this process may use).
    """

    method: str = "SL"
    init: object = None
    seed: int | None = None
    anchor: object = None
    p_min: int | None = None
    p_max: int | None = None
    rtol: float = 1e-6
    atol: float = 1e-14
    time_limit: float | None = None
    linear_solver: str | None = None
    karcher: float | None = None
    max_iterations: int | None = None
    backend: str | None = None
    eigensolver: str | None = None
    memory_budget: float | None = None
    reduction: str | None = None
    eigenpair: bool | None = None
    threads: int | None = None

    def validate(self) -> SolveOptions:
        """Self, or ValueError naming the first option that is not valid, or not taken by
        the method (:data:`shonan_gtsam.method_registry.METHODS`); the checks that need the
        problem's d are :func:`check_levels`'."""
        tolerance_check(self.rtol, self.atol)
        check_time_limit(self.time_limit)
        _check_count("max_iterations", self.max_iterations, low=0)
        _check_count("threads", self.threads)
        check_reduction(self.reduction)
        _check_choices(self)
        for name in ("p_min", "p_max"):
            value = getattr(self, name)
            if value is not None and not _is_int(value):
                raise ValueError(f"{name} must be an integer >= d, got {value!r}")
        if self.memory_budget is not None and not (
            _is_real(self.memory_budget) and self.memory_budget > 0
        ):
            raise ValueError(f"memory_budget must be None or bytes > 0, got {self.memory_budget!r}")
        _check_method(self)
        return self


def _check_choices(options: SolveOptions) -> None:
    """ValueError for a :class:`SolveOptions` field outside its choices: ``eigensolver``,
    ``linear_solver``, ``backend``, a named ``init``, ``karcher`` (a weight >= 0),
    ``eigenpair`` (a bool) and ``seed`` (an integer >= 0), each None or valid."""
    # the modules that define the choices import this one: imported when an option is checked
    from .factorization import EIGENSOLVERS
    from .methods import INITS
    from .native import LINEAR_SOLVERS
    from .staircase import BACKENDS

    _check_choice("eigensolver", options.eigensolver, EIGENSOLVERS)
    _check_choice("linear_solver", options.linear_solver, LINEAR_SOLVERS)
    _check_choice("backend", options.backend, BACKENDS)
    if isinstance(options.init, str) and options.init not in INITS:
        raise ValueError(f"init must be one of {INITS}, rotations or Values; got {options.init!r}")
    karcher = options.karcher
    if karcher is not None and not (_is_real(karcher) and 0 <= karcher < math.inf):
        raise ValueError(f"karcher must be None or a finite weight >= 0, got {karcher!r}")
    if options.eigenpair is not None and not isinstance(options.eigenpair, bool):
        raise ValueError(f"eigenpair must be None, True or False, got {options.eigenpair!r}")
    _check_count("seed", options.seed, low=0)


def _check_method(options: SolveOptions) -> None:
    """ValueError for an unknown method, or an option its entry of
    :data:`~shonan_gtsam.method_registry.METHODS` does not take."""
    name = options.method
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {list(METHODS)}")
    taken = METHODS[name].options
    given = [
        option
        for option in STAIRCASE_OPTIONS
        if getattr(options, option) is not None and option not in taken
    ]
    if given:
        raise staircase_only_error(given, name)
    given = [
        option
        for option in ("time_limit", "max_iterations")
        if getattr(options, option) is not None and option not in taken
    ]
    if given:
        raise ValueError(f"method {name!r} takes no {', '.join(given)}")
    if options.init is not None and "init" not in taken:
        raise ValueError(f"method {name!r} takes no initialization")


def staircase_only_error(names, method: str) -> ValueError:
    """The error for options (or callbacks) ``names`` given to a method outside the
    staircase."""
    return ValueError(
        f"{', '.join(names)}: options of the staircase presets, not of method {method!r}"
    )


def check_levels(options: SolveOptions, d: int) -> None:
    """The checks of :class:`SolveOptions` that need the problem's d: ValueError for a level
    below d or p_max below the (preset's) p_min; the staircase's levels are p >= d (Shonan
    Sec. 4)."""
    for name in ("p_min", "p_max"):
        check_level(name, getattr(options, name), d)
    preset = METHODS[options.method].preset
    if preset is not None and options.p_max is not None:
        low = options.p_min if options.p_min is not None else max(preset["p_min"] or d, d)
        if options.p_max < low:
            start = (
                ""
                if options.p_min is not None
                else f" (method {options.method} starts at p = {low})"
            )
            raise ValueError(f"p_max = {options.p_max} is below p_min = {low}{start}")


def check_level(name: str, value: int | None, d: int) -> None:
    """ValueError for a staircase level ``name`` = ``value`` below d (None: the default,
    accepted): the levels are p >= d (Shonan Sec. 4; SE-Sync's too)."""
    if value is not None and value < d:
        raise ValueError(f"{name} = {value} is below d = {d}: the staircase's levels are p >= d")


@dataclass(frozen=True)
class RobustOptions:
    """Options of :func:`shonan_gtsam.robust.solve_robust`.

    Attributes
    ----------
    loss, scheme : the robust loss (a key of :data:`shonan_gtsam.robust.LOSSES`) and its
        scheme (``"irls"`` or ``"gnc"``; None: the loss's first, :attr:`effective_scheme`).
    init : the start (a key of :data:`shonan_gtsam.robust.STARTS`; None: ``"l1"`` for IRLS,
        ``"sl"`` for GNC, :attr:`effective_init`). Formerly ``start``.
    scale_deg, inlier_deg : the loss scale and the inlier threshold, degrees (in
        :data:`shonan_gtsam.robust.ANGLE_RANGE_DEG`).
    final : the weights of the final inner problem (:data:`shonan_gtsam.robust.FINALS`).
    max_iterations : inner problems of the scheme (the final one not counted).
    step_tol : the scheme stops when no rotation moves by more than it (chordal) in an
        iteration, or the robust loss changes by less than it relative. Formerly ``tol``.
    time_limit : seconds for the whole call, or None.
    components : ``"each"`` or ``"largest"`` connected component.
    inner : the options of every inner problem (its ``rtol``, ``atol``, ``eigensolver``,
        ``memory_budget``, ``backend``, ``linear_solver``, ``karcher``, ``max_iterations``
        (LM iterations per level), ``p_max`` (the final problem's), ``reduction``,
        ``threads``); the inner problems are SL staircases from the scheme's rotations, so
        its ``method``, ``init``, ``seed``, ``anchor``, ``p_min``, ``eigenpair`` and
        ``time_limit`` are not theirs (:data:`NOT_INNER`).
    """

    loss: str = "gm"
    scheme: str | None = None
    init: str | None = None
    scale_deg: float = 5.0
    inlier_deg: float = 10.0
    final: str = "weighted"
    max_iterations: int = 50
    step_tol: float = 1e-3
    time_limit: float | None = 300.0
    components: str = "each"
    inner: SolveOptions = field(default_factory=SolveOptions)

    @property
    def effective_scheme(self) -> str:
        """The scheme that runs: ``scheme``, else the loss's first."""
        from .robust import SCHEMES  # robust imports this module

        return self.scheme or SCHEMES[self.loss][0]

    @property
    def effective_init(self) -> str:
        """The start that runs: ``init``, else ``"l1"`` for IRLS and ``"sl"`` for GNC."""
        return self.init or ("l1" if self.effective_scheme == "irls" else "sl")

    def validate(self) -> RobustOptions:
        """Self, or ValueError naming the first option that is not valid."""
        from .robust import ANGLE_RANGE_DEG, COMPONENTS, FINALS, SCHEMES, STARTS

        if self.loss not in SCHEMES:
            raise ValueError(f"unknown loss {self.loss!r}; choose from {list(SCHEMES)}")
        if self.scheme is not None and self.scheme not in SCHEMES[self.loss]:
            raise ValueError(
                f"loss {self.loss!r} is minimized by {list(SCHEMES[self.loss])}, "
                f"not {self.scheme!r}"
            )
        _check_choice("init", self.init, STARTS)
        _check_choice("final", self.final, FINALS, optional=False)
        _check_choice("components", self.components, COMPONENTS, optional=False)
        low, high = ANGLE_RANGE_DEG
        for name in ("scale_deg", "inlier_deg"):
            value = getattr(self, name)
            if not (_is_real(value) and low <= value <= high):
                raise ValueError(
                    f"{name} must be an angle in (0, {high:g}] degrees (at least "
                    f"{low:g}, the measurements' accuracy), got {value!r}"
                )
        check_time_limit(self.time_limit)
        _check_count("max_iterations", self.max_iterations, optional=False)
        if not (_is_real(self.step_tol) and math.isfinite(self.step_tol) and self.step_tol >= 0):
            raise ValueError(f"step_tol must be finite and >= 0, got {self.step_tol!r}")
        if not isinstance(self.inner, SolveOptions):
            raise TypeError(f"inner must be a SolveOptions, got {type(self.inner).__name__}")
        given = [
            name for name, default in NOT_INNER.items() if getattr(self.inner, name) != default
        ]
        if given:
            raise ValueError(
                f"inner {', '.join(given)}: not options of the inner problems "
                f"(SL staircases from the scheme's rotations, within the "
                f"call's time_limit)"
            )
        self.inner.validate()
        return self


#: The fields of :class:`SolveOptions` that solve_robust's inner problems do not take -> the
#: only value allowed in :attr:`RobustOptions.inner`.
NOT_INNER = {
    "method": "SL",
    "init": None,
    "seed": None,
    "anchor": None,
    "p_min": None,
    "eigenpair": None,
    "time_limit": None,
}


@dataclass(frozen=True)
class PoseOptions:
    """Options of :func:`shonan_gtsam.poses.solve_poses`.

    Attributes
    ----------
    rtol, atol : certified means F - bound <= max(rtol F, atol m median(kappa + tau)).
    p_max : the staircase's highest level (from p = d; at least d, checked by
        :func:`shonan_gtsam.poses.solve_poses` where d is known).
    time_limit : seconds for the whole call, or None.
    max_iterations : LM iterations per level.
    seed : seed of the escape's and the eigensolver's random vectors.
    threads : threads of the C++ kernels (BLAS runs on one), or None.
    """

    rtol: float = 1e-6
    atol: float = 1e-14
    p_max: int = 10
    time_limit: float | None = None
    max_iterations: int = 100
    seed: int = 0
    threads: int | None = None

    def validate(self) -> PoseOptions:
        """Self, or ValueError naming the first option that is not valid."""
        tolerance_check(self.rtol, self.atol)
        check_time_limit(self.time_limit)
        _check_count("max_iterations", self.max_iterations, optional=False)
        _check_count("p_max", self.p_max, low=2, optional=False)
        _check_count("threads", self.threads)
        return self


def with_keywords(options, default_type, keywords: dict, caller: str):
    """``options`` (an instance of ``default_type``, or None for its defaults) with the
    fields given as ``keywords`` replaced, validated; TypeError naming ``caller`` for a
    keyword that is no field."""
    if options is None:
        options = default_type()
    elif not isinstance(options, default_type):
        raise TypeError(
            f"{caller}() takes a {default_type.__name__} as options, got {type(options).__name__}"
        )
    names = {f.name for f in dataclasses.fields(default_type)}
    unknown = sorted(set(keywords) - names)
    if unknown:
        raise TypeError(
            f"{caller}() got unexpected keyword argument(s) {', '.join(unknown)}; "
            f"its options are {', '.join(sorted(names))}"
        )
    return dataclasses.replace(options, **keywords).validate() if keywords else options.validate()
