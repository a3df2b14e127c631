"""Single rotation averaging (Hartley et al. 2013, Sec. 5): the rotation R minimizing

    C(R) = sum_i w_i d(R_i, R)^p        (eq. 14, weighted; p = ``order``)

for the geodesic (angle) metric d = theta, the chordal metric ||R_i - R||_F = 2 sqrt(2)
sin(theta/2) or the quaternion metric min ||r_i -+ r|| = 2 sin(theta/4), with theta the angle of
R^T R_i (Table 2). The iterations run in the compiled core (``_core.averaging``).

Methods and where they are guaranteed (B(S, r): all R_i within angle r of some S):

====================  ==============  ======================================================
metric, order         algorithm       guarantee
====================  ==============  ======================================================
geodesic, 2           ``manton``      Alg. 1 (Manton's gradient descent, step 1), from R_1;
                                      unique minimum and convergence in B(S, pi/2)
                                      (Cor. 1, [53, Thm 5]); a local minimum elsewhere.
geodesic, 1           ``weiszfeld``   Sec. 5.4.1 in the tangent space, from the geodesic L2
                                      mean; converges to the global median in B(S, pi/4)
                                      unless all R_i lie on one geodesic ([20], [2]).
geodesic, 1           ``gradient``    Alg. 2, geodesic line search; converges when all R_i
                                      lie in a convex set (B(S, r), r < pi/2; Thm 6).
chordal, 2            ``svd``         Sec. 5.5 closed form: nearest rotation to sum w_i R_i;
                                      the global minimum anywhere (unique unless the top
                                      singular values tie).
chordal, 2            ``eigenvector`` Sec. 5.5 in quaternions: top eigenvector of
                                      sum w_i r_i r_i^T; the same global minimum.
chordal, 1            ``gradient``    Alg. 3 from the chordal L2 mean: a critical point
                                      (local minimum); the cost is not convex (Thm 11).
quaternion, 2         ``signed-sum``  Thm 9: sum w_i r_i normalized, signs towards the
                                      estimate; the global minimum in B(S, pi/2); elsewhere
                                      the signs are re-chosen until they settle (a local
                                      minimum over mean and signs).
quaternion, 1         ``gradient``    Sec. 5.8 (Alg. 3 modified) from the quaternion L2 mean:
                                      a critical point.
====================  ==============  ======================================================

In every case a global minimum lies in any convex set holding the R_i (Thm 5): in B(S, r)
for r < pi/2. Deviations from the paper: Alg. 2 starts at the geodesic L2 mean (the alternative
the paper suggests below it; ``init="best-sample"`` gives its line 2, at n^2 cost) and a
Weiszfeld iterate at a sample is handled by Vardi and Zhang's step (1 - kink/|r|)^+, which is
zero exactly when eq. 18 says the sample is the median, instead of displacing the iterate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from ..result import Report
from . import inputs, quaternion

#: (metric, order) -> the algorithms offered, the default first.
ALGORITHMS = {
    ("geodesic", 2): ("manton",),
    ("geodesic", 1): ("weiszfeld", "gradient"),
    ("chordal", 2): ("svd", "eigenvector"),
    ("chordal", 1): ("gradient",),
    ("quaternion", 2): ("signed-sum",),
    ("quaternion", 1): ("gradient",),
}
_CLOSED_FORMS = ("svd", "eigenvector")


@dataclass(frozen=True)
class MeanResult(Report):
    """A single rotation mean.

    rotation : (3, 3) the mean R.
    cost : sum_i w_i d(R_i, R)^order in the chosen metric (eq. 14).
    iterations : iterations of the algorithm (0 for the closed forms; sign passes for
        ``signed-sum``).
    converged : the last step was below ``tol`` (always True for the closed forms).
    """

    rotation: np.ndarray
    cost: float
    iterations: int
    converged: bool

    def brief_report(self) -> str:
        """One line: the cost, the iterations and whether they converged."""
        return (
            f"mean: cost {self.cost:.10g}, {self.iterations} iterations, "
            f"{'converged' if self.converged else 'not converged'}"
        )

    def full_report(self) -> str:
        """:meth:`brief_report`, then the mean rotation's rows."""
        rows = (" ".join(f"{value:+.9f}" for value in row) for row in self.rotation)
        return "\n".join([self.brief_report(), "rotation:", *(f"  {row}" for row in rows)])


def core_metric(metric: str):
    """The compiled core's Metric for "geodesic", "chordal" or "quaternion"."""
    if metric not in ("geodesic", "chordal", "quaternion"):
        raise ValueError(f"metric must be 'geodesic', 'chordal' or 'quaternion', got {metric!r}")
    return getattr(_core.averaging.Metric, metric)


def core_algorithm(metric: str, order: int, algorithm: str | None):
    """(name, the core's Algorithm) of ``algorithm`` (None: the default) for metric and order."""
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    offered = ALGORITHMS[(metric, order)]
    name = offered[0] if algorithm is None else algorithm
    if name not in offered:
        raise ValueError(f"the {metric} L{order} mean is computed by {offered}, not {algorithm!r}")
    return name, getattr(_core.averaging.Algorithm, name.replace("-", "_"))


def mean(
    rotations,
    *,
    metric: str = "geodesic",
    order: int = 2,
    weights=None,
    algorithm: str | None = None,
    init=None,
    tol: float = 1e-10,
    max_iterations: int = 1000,
) -> MeanResult:
    """The weighted mean of rotations (n, 3, 3) under ``metric`` and ``order`` (module table).

    Parameters
    ----------
    rotations : (n, 3, 3) rotations R_i.
    metric : ``"geodesic"``, ``"chordal"`` or ``"quaternion"``.
    order : 2 (L2 mean) or 1 (L1 mean, the median).
    weights : (n,) w_i >= 0, not all zero; ones by default.
    algorithm : one of ``ALGORITHMS[(metric, order)]``; the first by default.
    init : starting rotation (3, 3) of the iterative algorithms (for ``signed-sum``: the
        reference of the signs), ``"best-sample"`` (the sample of least cost, Alg. 2 line 2;
        n^2 work), or None for the paper's start (module docstring).
    tol : the iterations stop when a step is shorter than ``tol`` radians.
    max_iterations : iteration limit (``converged`` is False when it is reached).
    """
    R = inputs.rotations(rotations)
    w = inputs.weights(weights, len(R))
    core = core_metric(metric)
    name, algo = core_algorithm(metric, order, algorithm)
    q = quaternion.from_rotations(R)
    start = _start(q, w, core, order, name, init)
    s, cost, iterations, converged = _core.averaging.mean(
        q, w, core, order, algo, start, tol, max_iterations
    )
    return MeanResult(quaternion.to_rotations(s), float(cost), int(iterations), bool(converged))


def _start(q, w, core, order, name, init):
    """The starting quaternion the core gets (None: its default)."""
    if init is None:
        return None
    if name in _CLOSED_FORMS:
        raise ValueError(f"the {name} closed form takes no init")
    if isinstance(init, str):
        if init != "best-sample":
            raise ValueError(f"init must be a (3, 3) rotation, 'best-sample' or None, got {init!r}")
        return q[_core.averaging.best_sample(q, w, core, order)]
    return quaternion.from_rotations(inputs.rotation(init, "init")[None])[0]


def distances(rotations, S, *, metric: str = "geodesic") -> np.ndarray:
    """d(R_i, S) for rotations (n, 3, 3) and a rotation S (3, 3) (Table 2)."""
    from scipy.spatial.transform import Rotation

    R = inputs.rotations(rotations)
    S = inputs.rotation(S, "S")
    core_metric(metric)
    theta = (Rotation.from_matrix(S).inv() * Rotation.from_matrix(R)).magnitude()
    if metric == "chordal":
        return 2 * np.sqrt(2) * np.sin(theta / 2)
    if metric == "quaternion":
        return 2 * np.sin(theta / 4)
    return theta
