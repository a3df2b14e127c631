"""The methods of :func:`shonan_gtsam.solve`, one table: :data:`METHODS`.

Each entry says what the method is (its function, or the staircase preset it runs), its one
line of help (``shonan solve --help``), its default start and the options of
:class:`shonan_gtsam.options.SolveOptions` it takes; :data:`shonan_gtsam.methods.PRESETS`,
:data:`shonan_gtsam.methods.BASELINES`, the command line's method help and the options check
of :func:`shonan_gtsam.solve` are read from it. A new method is one entry here. This module
imports nothing heavy (the command line's help reads it before gtsam and scipy load): a
baseline's function is named ``"module:function"`` and imported on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module

__all__ = ["Method", "METHODS", "STAIRCASE_OPTIONS", "CALLBACKS"]

#: The options only the staircase presets take (every method takes ``rtol``, ``atol``,
#: ``seed``, ``anchor``, ``reduction`` and ``threads``).
STAIRCASE_OPTIONS = (
    "p_min",
    "p_max",
    "linear_solver",
    "karcher",
    "backend",
    "eigensolver",
    "memory_budget",
    "eigenpair",
)
#: The callbacks of :func:`shonan_gtsam.solve` that only the staircase calls (``on_phase``
#: is every method's).
CALLBACKS = ("progress", "on_iteration")


@dataclass(frozen=True)
class Method:
    """One method of :func:`shonan_gtsam.solve`.

    Attributes
    ----------
    help : one line, for ``shonan solve --help``.
    preset : the staircase's levels and options (p_min None: d), or None for a baseline.
    function : a baseline's ``"module:function"`` (in :mod:`shonan_gtsam`), called as
        ``function(problem, rtol=, atol=, **taken options)`` and returning a
        :class:`shonan_gtsam.result.Result`.
    init : the named start it begins from by default (None: its own, or none).
    options : the options it takes besides those of every method: ``init``,
        ``time_limit``, ``max_iterations`` for a baseline; every staircase option for a
        preset.
    """

    help: str
    preset: dict | None = None
    function: str | None = None
    init: str | None = None
    options: tuple[str, ...] = ()

    def solver(self):
        """The baseline's function, imported now."""
        assert self.function is not None, "only a baseline has a function"
        module, name = self.function.split(":")
        return getattr(import_module(f"shonan_gtsam.{module}"), name)


_STAIRCASE = ("init", "time_limit", "max_iterations", *STAIRCASE_OPTIONS, *CALLBACKS)


def _preset(help: str, **preset) -> Method:
    return Method(help, preset=preset, init="spectral", options=_STAIRCASE)


#: method name -> :class:`Method`. SA starts at p = 5, SL at p = d ("starting low");
#: S3/S4/S5 optimize one level only (no guarantee; the certificate is still reported); SK is
#: SA with the Karcher-mean gauge prior at every level (weight 1), whose dense Hessian term
#: the Woodbury solver keeps out of the sparse factorization (docs/performance.md).
METHODS = {
    "SL": _preset(
        "Shonan staircase from p = d ('starting low', spectral start): the default",
        p_min=None,
        p_max=30,
    ),
    "SA": _preset("Shonan staircase from p = 5 (the Shonan paper's SA)", p_min=5, p_max=30),
    "S3": _preset(
        "Shonan at the single level p = 3 (no escape; certificate still reported)", p_min=3, p_max=3
    ),
    "S4": _preset("Shonan at the single level p = 4", p_min=4, p_max=4),
    "S5": _preset("Shonan at the single level p = 5", p_min=5, p_max=5),
    "SK": _preset(
        "SA with a Karcher-mean gauge prior at every level (the Shonan paper's SK)",
        p_min=5,
        p_max=30,
        karcher=1.0,
        linear_solver="woodbury",
    ),
    "LM": Method(
        "GTSAM's Levenberg-Marquardt on BetweenFactorRot3 (local; geodesic cost)",
        function="baselines.local:solve_lm",
        init="spectral",
        options=("init", "max_iterations"),
    ),
    "BD": Method(
        "block-coordinate descent on the SDP relaxation (Eriksson et al. 2018)",
        function="baselines.bcd:solve_bcd",
        options=("init", "time_limit", "max_iterations"),
    ),
    "RAveSS": Method(
        "the RAveSS paper's primal-dual method (Moreira et al. 2021)",
        function="baselines.primal_dual:solve_primal_dual",
        options=("time_limit", "max_iterations"),
    ),
    "C-RAveSS": Method(
        "closed-form optimum of a cycle graph (RAveSS Thm 4; cycles only)",
        function="baselines.cycle:solve_cycle",
    ),
    "govindu": Method(
        "Govindu's quaternion method (Hartley et al.'s survey, Sec. 7.1.2)",
        function="averaging.multiple:govindu",
    ),
    "chordal-linear": Method(
        "chordal linear averaging, SVD then projection (Martinec & Pajdla)",
        function="averaging.multiple:chordal_linear",
    ),
    "block-jacobi": Method(
        "block-Jacobi sweeps of single-rotation averaging (Hartley et al.)",
        function="averaging.multiple:block_jacobi",
        options=("init", "max_iterations"),
    ),
    "l1-weiszfeld": Method(
        "L1 averaging by Weiszfeld sweeps (Hartley et al., Sec. 7.5)",
        function="averaging.multiple:l1_weiszfeld",
        options=("init", "max_iterations"),
    ),
}
