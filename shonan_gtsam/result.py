"""Result types shared by every solver: Status, LevelRecord, Result."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import gtsam
import numpy as np

from .graph import rotations_to_values


class Status(enum.Enum):
    """How a solve ended (after SE-Sync's GlobalOpt / SaddlePoint / EigImprecision / ...)."""

    CERTIFIED = "certified optimum"
    MAX_RANK = "p_max reached without a certificate"
    EIG_IMPRECISE = "eigensolver did not converge; optimality not verified"
    TIME_LIMIT = "time limit reached"
    NOT_TIGHT = "relaxation not tight: rounded cost above the certified lower bound"
    PRECISION_LIMIT = "optimal within floating-point precision, bound above the tolerance"
    SUBOPTIMAL = "not certified: lambda_min(C) < 0 beyond the tolerance (suboptimal or unconverged)"


@dataclass
class LevelRecord:
    """One step of the Riemannian staircase at level p."""

    p: int
    lm_iterations: int
    cost: float               # f(S) of the lifted solution at this level
    lambda_min: float         # estimate of lambda_min(C) (Shonan eq. 21)
    lambda_lower: float       # proven lower bound on lambda_min(C), from an LDL^T inertia
    eig_residual: float       # ||C v - lambda v|| of the computed eigenpair (unit v)
    seconds_lm: float
    seconds_eig: float
    seconds_escape: float = 0.0


@dataclass
class Result:
    """Rotations, certificate and timings of a solve.

    ``cost`` is f(R) = sum kappa ||R_j - R_i R_ij||^2 at the returned rotations;
    ``lower_bound`` a proven lower bound on the optimum f*, rounding included
    (:func:`shonan_gtsam.certificate.dual_bound`); ``suboptimality = cost - lower_bound``
    bounds f(R) - f*.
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
        """``gtsam.Values`` of Rot3 / Rot2 under the user's keys (isolated keys omitted)."""
        solved = ~np.isin(self.keys, self.isolated_keys)
        return rotations_to_values(self.keys[solved], self.rotations[solved])

    def summary(self) -> str:
        return (f"{self.method}: {self.status.value}; f = {self.cost:.9g}, bound "
                f"{self.suboptimality:.3g} ({self.relative_suboptimality:.3g} relative), "
                f"lambda_min = {self.lambda_min:.3g}, p = {self.p}, "
                f"{self.timings.get('total', float('nan')):.3f} s")
