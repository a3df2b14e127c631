"""Accuracy of estimated rotations against ground truth, after a robust global alignment.

The gauge of rotation averaging is a global rotation G (R_i -> G R_i leaves every R_i^T R_j
unchanged). It is estimated robustly as the L1 single-rotation mean (Hartley et al., IJCV 2013,
Sec. 5.4: Weiszfeld on the geodesic distance) of G_i = R_gt,i R_est,i^T, so that a few badly
estimated cameras do not tilt the alignment; the error of camera i is the angle of
R_gt,i^T G R_est,i in degrees.

The area under the recall curve of relative rotation errors (GLOMAP's AUC@t, which needs no
alignment): for every pair i < j the angle e_ij of (R_est,i^T R_est,j)(R_gt,i^T R_gt,j)^T, and
AUC@t = (1/t) int_0^t F(e) de with F the fraction of pairs with error <= e, i.e.
sum over e_ij <= t of (1 - e_ij / t) / #pairs (a pair with a missing camera never within).
e_ij is the angle between D_i = R_est,i R_gt,i^T and D_j (R_gt,i^T D_i^T D_j R_gt,i is the
relative error), so with unit quaternions q_i of D_i, cos(e_ij / 2) = |q_i . q_j|: all
n(n-1)/2 pairs in blocks of rows, O(n) memory per row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .averaging import mean
from .result import Report

#: Thresholds (degrees) of the fractions reported by :func:`accuracy`.
THRESHOLDS_DEG = (1.0, 2.0, 5.0)
#: Thresholds (degrees) of the relative-rotation AUC (:func:`relative_auc`), as GLOMAP's.
AUC_THRESHOLDS_DEG = (1.0, 5.0, 10.0)
#: Pairs per block of :func:`relative_auc`.
_AUC_BLOCK = 1 << 22


@dataclass
class Accuracy(Report):
    """Angular errors of aligned estimates (degrees) and their statistics.

    Attributes
    ----------
    errors_deg : (n,) error of each camera (NaN where the estimate is missing).
    alignment : (3, 3) the gauge G applied to the estimate.
    mean_deg, median_deg, max_deg : statistics over the estimated cameras.
    within : {threshold: fraction of the estimated cameras with error <= threshold}.
    missing : number of cameras without an estimate (NaN rotations, e.g. isolated keys).
    auc : {threshold: AUC of the relative rotation errors} (:func:`relative_auc`, in [0, 1]).
    """

    errors_deg: np.ndarray
    alignment: np.ndarray
    mean_deg: float
    median_deg: float
    max_deg: float
    within: dict
    missing: int
    auc: dict

    def brief_report(self) -> str:
        """One line: the error's median, mean and max, the fractions within the thresholds,
        the relative AUCs and the missing cameras (``summary()``, its former name)."""
        fractions = ", ".join(f"{100 * v:.1f} % <= {k:g} deg" for k, v in self.within.items())
        aucs = " / ".join(f"{100 * v:.1f}" for v in self.auc.values())
        return (
            f"error vs ground truth: median {self.median_deg:.3f} deg, mean "
            f"{self.mean_deg:.3f}, max {self.max_deg:.3f}; {fractions}; relative AUC@"
            f"{'/'.join(f'{k:g}' for k in self.auc)} deg {aucs} %"
            + (f"; {self.missing} missing" if self.missing else "")
        )

    def full_report(self) -> str:
        """:meth:`brief_report`, then the error's quartiles and the alignment G."""
        errors = self.errors_deg[np.isfinite(self.errors_deg)]
        quartiles = np.percentile(errors, [25, 50, 75]) if len(errors) else [np.nan] * 3
        rows = [" ".join(f"{value:+.6f}" for value in row) for row in self.alignment]
        return "\n".join(
            [
                self.brief_report(),
                "error quartiles (deg): " + ", ".join(f"{q:.3f}" for q in quartiles),
                "alignment G:",
                *(f"  {row}" for row in rows),
            ]
        )


def angles_deg(A: np.ndarray) -> np.ndarray:
    """Rotation angles (degrees) of rotations A (k, 3, 3): 2 asin(||A - I||_F / sqrt(8))."""
    chord = np.linalg.norm(A - np.eye(3), axis=(1, 2)) / np.sqrt(8.0)
    return np.degrees(2 * np.arcsin(np.clip(chord, 0.0, 1.0)))


def accuracy(estimate, truth) -> Accuracy:
    """Errors of ``estimate`` (n, 3, 3) against ``truth`` (n, 3, 3), same index order, after
    the robust alignment of the module docstring. Rows of ``estimate`` holding NaN count as
    missing."""
    estimate, truth = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    if estimate.shape != truth.shape or estimate.ndim != 3 or estimate.shape[1:] != (3, 3):
        raise ValueError(
            f"estimate and truth must both be (n, 3, 3), got {estimate.shape} and {truth.shape}"
        )
    if not np.isfinite(truth).all():
        raise ValueError("truth holds NaN or infinite values")
    present = np.isfinite(estimate).all(axis=(1, 2))
    if not present.any():
        raise ValueError("no camera has an estimate")
    E, T = estimate[present], truth[present]
    G = mean(T @ np.swapaxes(E, 1, 2), order=1).rotation
    errors = np.full(len(estimate), np.nan)
    errors[present] = angles_deg(np.swapaxes(T, 1, 2) @ G @ E)
    valid = errors[present]
    return Accuracy(
        errors,
        G,
        float(valid.mean()),
        float(np.median(valid)),
        float(valid.max()),
        {t: float(np.mean(valid <= t)) for t in THRESHOLDS_DEG},
        int((~present).sum()),
        relative_auc(estimate, truth),
    )


def relative_auc(estimate, truth, thresholds=AUC_THRESHOLDS_DEG) -> dict:
    """{t: AUC@t} of the relative rotation errors of all pairs (module docstring) of
    ``estimate`` and ``truth`` (n, 3, 3); rows of ``estimate`` holding NaN are missing."""
    from scipy.spatial.transform import Rotation

    estimate, truth = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    n = len(truth)
    pairs = n * (n - 1) // 2
    present = np.isfinite(estimate).all(axis=(1, 2))
    D = estimate[present] @ np.swapaxes(truth[present], 1, 2)
    # scipy's conversion, not so.rotations_to_quaternions (docs/design.md: quaternion <-> matrix)
    q = Rotation.from_matrix(D).as_quat() if len(D) else np.zeros((0, 4))
    sums = np.zeros(len(thresholds))
    limits = np.radians(np.asarray(thresholds, dtype=float))
    rows = max(1, _AUC_BLOCK // max(len(q), 1))
    for start in range(0, len(q), rows):
        block = np.abs(q[start : start + rows] @ q[start:].T)
        upper = np.arange(block.shape[0])[:, None] < np.arange(block.shape[1])[None, :]
        e = 2 * np.arccos(np.minimum(block[upper], 1.0))
        e = e[e <= limits[-1]]
        sums += [np.sum(1 - e[e <= t] / t) for t in limits]
    return {t: float(v / pairs) if pairs else 1.0 for t, v in zip(thresholds, sums)}
