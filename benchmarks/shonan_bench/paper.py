"""The papers' experiments: published values, problems, protocols and success criteria.

Shonan paper (Dellaert, Rosen, Wu, Mahony, Carlone, "Shonan Rotation Averaging: Global
Optimality by Surfing SO(p)^n", ECCV 2020):

- Table 1 (Sec. 5.1): SA from a Haar-random point of SO(5)^n on the SLAM benchmarks,
  terminal level p, lambda_min at termination (>= -1e-4 required) and f_SDP.
  :func:`table1_problem` reads a file as the paper's GTSAM code did (every measurement kept,
  kappa = 1/sigma^2 on isotropic rotation noise and kappa = 1 elsewhere, see
  :meth:`Problem.from_pose_graph`), and f_SDP is GTSAM's cost 0.5 sum kappa ||.||^2, i.e.
  ``Problem.gtsam_error_from_cost`` of ours: smallGrid3D (the only graph whose published f_SDP is a
  certified optimum) gives 484.976, printed 4.850e2.
- Table 2 (Sec. 5.2): cycle graphs, n poses on a circular trajectory, measurements perturbed
  by random-axis rotations with angles ~ N(0, sigma^2)
  (:func:`shonan_gtsam.synthetic.cycle_graph`), random initial rotations with angles uniform
  in (-pi, pi) (:func:`shonan_gtsam.synthetic.random_initialization`). A run is a success when
  it is "certified by the minimum eigenvalue lambda_min >= -1e-4, or within 5% of the optimal
  cost" (:attr:`Trial.success`); error and time are averaged over 5 runs.
- Tables 3-7 (Sec. 5.3, App. C): YFCC structure-from-motion graphs (not distributed with the
  paper); App. C runs SA, SL, S3, S4, S5 and SK from 10 random initializations per graph and
  claims that SL is on par with or faster than SA (C.1). :func:`dataset_trials` runs that
  protocol on any graph at hand.

RAveSS paper (Moreira, Marques, Costeira, "Rotation Averaging in a Split Second: A Primal-Dual
Method and a Closed-Form for Cycle Graphs", ICCV 2021):

- Table 1: f* = -(3n + 2 sum tr(R~_ij R_j R_i^T)) at the optimum, kappa = 1, the first
  measurement per pair (:func:`ravess_problem`, :func:`ravess_objective`). The paper's
  garage and cubicle values come out when the measurements are built from the file's
  quaternions as printed, without re-normalizing them.
- Table 2: the closed-form C-RAveSS on cycle graphs (the Table 2 generator above), |lambda_0|
  at machine precision, and delta* = f(SA) - f(C-RAveSS) (orders of magnitude).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import io
from ..certificate import certificate_matrix, certify, lambda_blocks
from .gtsam_peer import gtsam_from_problem, gtsam_staircase
from ..methods import PRESETS, solve
from ..problem import Problem, duplicate_mask
from ..result import Result
from ..certificate import certify_rotations
from ..synthetic import cycle_graph, random_initialization

#: Shonan paper, Table 1 (registry name -> row): relaxation rank p at termination, lambda_min,
#: f_SDP (GTSAM's 0.5 sum kappa ||.||^2) and the two time columns as printed ("opt." and
#: "min. eig."; the second always slightly exceeds the first, so it may be the total). The
#: extracted text lost the torus row (only an unlabelled "-2.560e-4" survives), so torus3D
#: has no published values here.
SHONAN_TABLE1 = {
    "smallGrid3D": dict(n=125, m=297, p=5, lambda_min=-9.048e-6, f_sdp=4.850e2,
                        seconds_opt=2.561e-1, seconds_eig=2.613e-1),
    "sphere2500": dict(n=2500, m=4949, p=6, lambda_min=-1.679e-4, f_sdp=5.024e0,
                       seconds_opt=1.478e1, seconds_eig=1.593e1),
    "parking-garage": dict(n=1661, m=6275, p=5, lambda_min=1.176e-4, f_sdp=2.043e-1,
                           seconds_opt=1.351e1, seconds_eig=1.420e1),
    "cubicle": dict(n=5750, m=16869, p=5, lambda_min=-9.588e-5, f_sdp=3.129e1,
                    seconds_opt=1.148e2, seconds_eig=1.208e2),
    "torus3D": dict(n=5000, m=9048, p=None, lambda_min=None, f_sdp=None,
                    seconds_opt=None, seconds_eig=None),
}

#: Shonan paper, Table 2: (n, sigma) -> method -> (error %, time s, success %); None = nan.
SHONAN_TABLE2 = {
    (20, 0.2): {"SA": (0.000, 0.030, 100), "BD": (1.397, 0.374, 60), "LM": (-0.001, 0.003, 80)},
    (20, 0.5): {"SA": (0.000, 0.037, 100), "BD": (0.014, 0.446, 40), "LM": (-0.001, 0.004, 20)},
    (50, 0.2): {"SA": (0.000, 0.141, 100), "BD": (0.291, 6.261, 60), "LM": (-0.039, 0.011, 20)},
    (50, 0.5): {"SA": (0.000, 0.194, 100), "BD": (-7.472, 6.823, 60), "LM": (-0.008, 0.014, 40)},
    (100, 0.2): {"SA": (0.000, 0.403, 100), "BD": (None, None, 0), "LM": (-0.014, 0.016, 20)},
    (100, 0.5): {"SA": (0.000, 0.373, 100), "BD": (3.912, 32.982, 20), "LM": (-0.142, 0.023, 60)},
    (200, 0.2): {"SA": (0.000, 1.275, 100), "BD": (None, None, 0), "LM": (-0.102, 0.049, 60)},
    (200, 0.5): {"SA": (0.000, 1.845, 100), "BD": (None, None, 0), "LM": (-0.293, 0.046, 40)},
}

#: Shonan paper, Table 3 (YFCC, sigma = 0.2): dataset -> (n, m, method -> (error %, time s,
#: success %)).
SHONAN_TABLE3 = {
    "reichstag": (71, 2554, {"SA": (0.000, 0.197, 100), "BD": (0.000, 0.247, 100),
                             "LM": (0.001, 0.085, 80)}),
    "pantheon_interior": (186, 10000, {"SA": (0.000, 0.971, 100), "BD": (0.000, 1.823, 100),
                                       "LM": (0.001, 0.313, 100)}),
}

NAN = float("nan")

#: Shonan paper, App. C Tables 4-7 (YFCC, 10 random initializations): table -> dataset ->
#: (n, m, method -> (error %, min s, avg s, max s, success %)). NAN where the paper prints
#: nan; None where the extracted text lost the number (Table 5's max column and many of
#: Table 7's min and avg columns are illegible).
SHONAN_YFCC = {
    4: {
        "statue_of_liberty_1": (19, 54, {
            "SA": (0.0, 0.038, 0.313, 1.211, 100), "SL": (0.0, 0.010, 0.219, 0.901, 100),
            "S3": (NAN, NAN, NAN, NAN, 0), "S4": (0.001, 0.009, 0.016, 0.019, 30),
            "S5": (0.001, 0.010, 0.018, 0.022, 40), "SK": (-0.0, 0.008, 0.108, 0.459, 100)}),
        "natural_history_museum_london": (30, 274, {
            "SA": (0.0, 0.019, 0.036, 0.049, 100), "SL": (0.0, 0.011, 0.021, 0.068, 100),
            "S3": (0.0, 0.010, 0.013, 0.015, 60), "S4": (0.0, 0.011, 0.016, 0.021, 100),
            "S5": (0.0, 0.009, 0.014, 0.018, 100), "SK": (-0.0, 0.021, 0.022, 0.024, 100)}),
        "statue_of_liberty_2": (39, 156, {
            "SA": (0.0, 0.030, 0.063, 0.094, 100), "SL": (0.001, 0.011, 0.034, 0.060, 100),
            "S3": (0.0, 0.010, 0.028, 0.046, 40), "S4": (0.0, 0.011, 0.024, 0.047, 100),
            "S5": (0.0, 0.010, 0.030, 0.057, 100), "SK": (0.0, 0.019, 0.050, 0.113, 100)}),
        "taj_mahal_entrance": (42, 1272, {
            "SA": (0.0, 0.071, 0.117, 0.165, 100), "SL": (0.0, 0.032, 0.043, 0.062, 100),
            "S3": (0.0, 0.037, 0.046, 0.063, 80), "S4": (0.0, 0.033, 0.042, 0.051, 100),
            "S5": (0.0, 0.032, 0.037, 0.039, 100), "SK": (-0.0, 0.070, 0.081, 0.092, 100)}),
        "sistine_chapel_ceiling_1": (49, 1754, {
            "SA": (0.0, 0.102, 0.173, 0.246, 100), "SL": (0.0, 0.064, 0.085, 0.108, 100),
            "S3": (0.0, 0.057, 0.073, 0.087, 60), "S4": (0.0, 0.072, 0.121, 0.293, 100),
            "S5": (0.0, 0.064, 0.083, 0.095, 100), "SK": (-0.0, 0.102, 0.116, 0.130, 100)}),
    },
    5: {
        "sistine_chapel_ceiling_2": (51, 1670, {
            "SA": (0.0, 0.101, 0.162, None, None), "SL": (0.0, 0.065, 0.115, None, 100),
            "S3": (0.0, 0.076, 0.081, None, 50), "SK": (-0.0, 0.097, 0.127, None, 100)}),
        "milan_cathedral": (69, 2782, {
            "SA": (0.0, 0.175, 0.203, None, 100), "SL": (0.0, 0.078, 0.092, None, 100),
            "SK": (-0.0, 0.170, 0.190, None, 100)}),
        "reichstag": (71, 2554, {
            "SA": (0.0, 0.166, 0.291, None, 100), "SL": (0.0, 0.073, 0.084, None, 100),
            "SK": (-0.0, 0.179, 0.193, None, 100)}),
        "piazza_dei_miracoli": (74, 3456, {
            "SA": (0.0, 0.261, 0.353, None, 100), "SL": (0.0, 0.092, 0.119, None, 100),
            "S3": (0.0, 0.102, 0.119, None, 90), "SK": (-0.0, 0.260, 0.344, None, 100)}),
        "ruins_of_st_pauls": (82, 4998, {
            "SA": (0.0, 0.337, 0.426, None, 100), "SL": (0.0, 0.149, 0.173, None, 100),
            "SK": (-0.0, 0.372, 0.450, None, 100)}),
        "mount_rushmore": (83, 4012, {
            "SA": (0.0, 0.264, 0.366, None, 100), "SL": (0.0, 0.105, 0.123, None, 100),
            "SK": (-0.0, 0.263, 0.306, None, 100)}),
        "london_bridge_3": (88, 1500, {
            "SA": (0.0, 0.113, 0.141, None, 100), "SL": (0.0, 0.050, 0.070, None, 100),
            "S3": (0.0, 0.052, 0.066, None, 90), "SK": (-0.0, 0.115, 0.128, None, 100)}),
        "palace_of_versailles_chapel": (91, 3964, {
            "SA": (0.0, 0.296, 0.319, None, 100), "SL": (0.0, 0.102, 0.118, None, 100),
            "SK": (-0.0, 0.291, 0.313, None, 100)}),
        "pieta_michelangelo": (93, 7728, {
            "SA": (0.0, 0.540, 0.709, None, 100), "SL": (0.0, 0.194, 0.220, None, 100),
            "SK": (-0.0, 0.538, 0.559, None, 100)}),
        "blue_mosque_interior_2": (95, 2288, {
            "SA": (0.0, 0.169, 0.220, None, 100), "SL": (0.0, 0.075, 0.149, None, 100),
            "S3": (0.0, 0.087, 0.106, None, 90), "SK": (-0.0, 0.172, 0.200, None, 100)}),
        "st_vitus_cathedral": (97, 8334, {
            "SA": (0.0, 0.592, 0.909, None, 100), "SL": (0.0, 0.250, 0.291, None, 100),
            "S3": (0.0, 0.252, 0.298, None, 90), "SK": (-0.0, 0.571, 0.650, None, 100)}),
    },
    6: {
        "big_ben_1": (101, 1880, {
            "SA": (0.0, 0.196, 4.084, 30.563, 100), "SL": (0.0, 0.080, 0.348, 1.285, 100),
            "S3": (0.0, 0.105, 0.127, 0.199, 70), "S4": (0.0, 0.090, 0.118, 0.172, 60),
            "S5": (0.0, 0.077, 0.140, 0.197, 80), "SK": (0.0, 0.185, 1.001, 5.572, 100)}),
        "london_bridge_2": (106, 2742, {
            "SA": (0.0, 0.220, 0.351, 1.218, 100), "SL": (0.0, 0.091, 0.114, 0.136, 100),
            "SK": (-0.0, 0.222, 0.243, 0.264, 100)}),
        "palazzo_pubblico": (112, 4420, {
            "SA": (0.0, 0.331, 0.373, 0.427, 100), "SL": (0.0, 0.155, 0.262, 0.926, 100),
            "SK": (-0.0, 0.340, 0.382, 0.442, 100)}),
        "london_bridge_1": (118, 5690, {
            "SA": (0.0, 0.416, 0.472, 0.543, 100), "SL": (0.0, 0.168, 0.203, 0.285, 100),
            "SK": (-0.0, 0.423, 0.469, 0.536, 100)}),
        "national_gallery_london": (124, 2160, {
            "SA": (0.0, 0.186, 0.233, 0.351, 100), "SL": (0.0, 0.089, 0.107, 0.131, 100),
            "SK": (-0.0, 0.179, 0.210, 0.246, 100)}),
        "lincoln_memorial": (127, 3516, {
            "SA": (0.0, 0.324, 0.374, 0.548, 100), "SL": (0.0, 0.119, 0.135, 0.185, 100),
            "SK": (-0.0, 0.259, 0.301, 0.329, 100)}),
        "grand_central_terminal_new_york": (132, 5880, {
            "SA": (0.0, 0.414, 0.584, 1.043, 100), "SL": (0.0, 0.187, 0.220, 0.291, 100),
            "SK": (-0.0, 0.528, 0.586, 0.661, 100)}),
        "paris_opera_2": (133, 10778, {
            "SA": (0.0, 0.809, 0.888, 0.982, 100), "SL": (0.0, 0.341, 0.395, 0.478, 100),
            "SK": (-0.0, 0.837, 0.906, 1.058, 100)}),
    },
    7: {
        "st_peters_basilica_interior_2": (173, 11688, {
            "SA": (0.0, 0.948, 1.165, 1.738, 100), "SL": (0.0, 0.557, 0.713, 0.897, 100),
            "S3": (0.0, 0.531, 0.587, 0.715, 80)}),
        "pantheon_interior": (186, 10000, {
            "SA": (0.0, 0.852, 1.001, 1.570, 100), "SL": (0.0, 0.449, 0.509, 0.623, 100),
            "S3": (0.0, 0.455, 0.530, 0.642, 100)}),
        "florence_cathedral_dome_interior_1": (213, 31040, {
            "SA": (0.0, 2.435, 2.848, 3.226, 100), "SL": (0.0, 1.869, 2.170, 2.499, 100),
            "S3": (0.0, None, 2.209, 2.814, 100)}),
        "paris_opera_1": (254, 45754, {
            "SA": (0.0, 3.673, 4.145, 4.467, 100), "SL": (0.0, None, None, 2.677, 100),
            "S3": (0.0, 1.683, 2.104, 2.510, 100)}),
        "pike_place_market": (265, 53242, {
            "SA": (0.0, 4.437, 5.255, 7.285, 100), "SL": (0.0, None, None, 3.400, 100),
            "S3": (0.0, 2.122, 2.246, 2.384, 100)}),
        "blue_mosque_interior_1": (272, 40292, {
            "SA": (0.0, None, 4.153, 4.964, 100), "SL": (0.0, None, None, 2.991, 100),
            "S3": (0.0, None, 2.997, 3.645, 100)}),
        "notre_dame_rosary_window": (326, 93104, {
            "SA": (0.0, None, None, 10.515, 100), "SL": (0.0, None, None, 4.690, 100),
            "S3": (0.0, None, 4.326, 5.012, 100)}),
        "british_museum": (344, 45450, {
            "SA": (0.0, None, 4.851, 7.846, 100), "SL": (0.0, None, 2.558, 3.400, 100),
            "S3": (0.0, None, 2.558, 3.911, 100)}),
        "palace_of_westminster": (345, 11522, {
            "SA": (0.0, None, 1.480, 1.692, 100), "SL": (0.0, None, None, 1.242, 100),
            "S3": (0.0, None, 1.038, 2.397, 100)}),
        "louvre": (367, 26656, {
            "SA": (0.0, None, 3.141, 3.709, 100), "SL": (0.0, None, None, 3.265, 100),
            "S3": (0.0, None, 2.058, 2.495, 100)}),
        "st_peters_basilica_interior_1": (365, 55024, {
            "SA": (0.0, None, 5.654, 6.295, 100), "SL": (0.0, None, None, 4.995, 100),
            "S3": (0.0, None, 4.169, 4.728, 100)}),
        "st_pauls_cathedral": (370, 83060, {
            "SA": (0.0, None, 7.861, 8.384, 100), "SL": (0.0, None, None, 4.373, 100),
            "S3": (0.0, None, 4.176, 6.689, 100)}),
        "westminster_abbey_1": (501, 38863, {
            "SA": (0.0, None, 4.582, 4.957, 100), "SL": (0.0, None, None, 2.710, 100),
            "S3": (0.0, None, 2.693, 3.385, 100)}),
        "pantheon_exterior": (720, 49256, {
            "SA": (0.0, None, None, 11.202, 100), "SL": (0.0, None, None, 6.765, 100),
            "S3": (0.0, 4.091, 4.945, 6.156, 100)}),
    },
}

#: RAveSS paper, Table 1 (registry name -> row): its dataset label, n, m (pairs kept), f*
#: and RAveSS's time; Shonan's and SE-Sync's |lambda_0|, delta* = f* - f (orders of
#: magnitude) and time. Grid3D and Rim are not in the shared datasets.
RAVESS_TABLE1 = {
    "smallGrid3D": dict(label="SmallGrid", n=125, m=297, f_star=-2118.202, seconds=0.02,
                        sa=(1e-7, -1e-4, 0.55), sesync=(1e-8, -1e-5, 0.09)),
    "parking-garage": dict(label="Garage", n=1661, m=6275, f_star=-42632.998, seconds=0.06,
                           sa=(1e-5, -1e-1, 24.5), sesync=(1e-14, -1e-10, 0.99)),
    "sphere_bignoise_vertex3": dict(label="Sphere", n=2200, m=8647, f_star=-56981.692,
                                    seconds=0.36, sa=(1e-7, -1e-3, 30.1),
                                    sesync=(1e-9, -1e-5, 2.79)),
    "torus3D": dict(label="Torus3D", n=5000, m=9048, f_star=-69227.058, seconds=0.35,
                    sa=(1e-6, -1e-2, 98.8), sesync=(1e-9, -1e-5, 3.86)),
    "cubicle": dict(label="Cubicle", n=5750, m=12486, f_star=-92163.079, seconds=0.46,
                    sa=(1e-5, -1e-2, 96.8), sesync=(1e-8, -1e-4, 2.49)),
    "grid3D": dict(label="Grid3D", n=8000, m=22236, f_star=-157206.257, seconds=1.78,
                   sa=(1e-7, -1e-2, 154.54), sesync=(1e-9, -1e-4, 11.69)),
    "rim": dict(label="Rim", n=10195, m=22251, f_star=-164037.930, seconds=5.92,
                sa=(1e-5, -1e-1, 221.63), sesync=(1e-12, -1e-7, 8.73)),
}

#: RAveSS paper, Table 2: (n, sigma) -> method -> (|lambda_0| or mean delta*, mean time s);
#: None where the extracted table has no number. delta* = f(method) - f(C-RAveSS) (orders
#: of magnitude, as printed), averaged over 20 simulations.
RAVESS_TABLE2 = {
    (20, 0.2): {"C-RAveSS": (1e-15, None), "SA": (1e-4, None), "BD": (1e-3, None)},
    (20, 0.5): {"C-RAveSS": (1e-15, 0.00007), "SA": (1e-4, 0.12), "BD": (1e-3, 0.23)},
    (50, 0.2): {"C-RAveSS": (1e-15, 0.00008), "SA": (1e-3, None), "BD": (1e-3, 4.48)},
    (50, 0.5): {"C-RAveSS": (1e-15, None), "SA": (1e-2, 0.32), "BD": (1e-3, 6.80)},
    (100, 0.2): {"C-RAveSS": (1e-15, 0.00009), "SA": (1e-2, 0.42), "BD": (1e-3, 51.75)},
    (100, 0.5): {"C-RAveSS": (1e-15, 0.00009), "SA": (1e-2, 0.50), "BD": (1e-3, 96.19)},
    (200, 0.2): {"C-RAveSS": (1e-15, None), "SA": (1e-2, 0.74), "BD": (1e-3, None)},
    (200, 0.5): {"C-RAveSS": (1e-15, 0.00010), "SA": (1e-1, 1.10), "BD": (1e-3, None)},
}

#: The Shonan paper's success test (Sec. 5.2).
SUCCESS_LAMBDA, SUCCESS_RELATIVE_COST = -1e-4, 0.05

#: The pseudo-method name of GTSAM 4.3's ``gtsam.ShonanAveraging3`` in trials.
GTSAM = "GTSAM"
#: Level at which SA and GTSAM start (Shonan Sec. 5: "at level p = 5").
P_MIN = PRESETS["SA"]["p_min"]


@dataclass
class Trial:
    """One method from one seeded start, measured against the certified optimum.

    ``dataset`` is None for the synthetic cycles (then ``sigma`` is their noise level) and
    the registry name of a graph otherwise (then ``sigma`` is None). ``lambda_min`` is the
    method's own estimate at its last level (GTSAM's for GTSAM); ``certified`` is our proven
    bound's verdict on the returned rotations; ``p`` the terminal level; ``levels`` the
    staircase trace, (p, f(S), lambda_min) per level (a baseline's single certificate at
    p = d; empty for GTSAM); ``lambda_checked`` (GTSAM only) :func:`lifted_lambda` of its
    last lifted point, below -1e-4 where GTSAM's own lambda_min test passed wrongly.
    """

    n: int
    sigma: float | None
    seed: int
    method: str
    cost: float
    optimum: float
    lambda_min: float
    certified: bool
    status: str
    seconds: float
    p: int | None = None
    dataset: str | None = None
    levels: tuple = ()
    lambda_checked: float | None = None

    @property
    def false_certificate(self) -> bool:
        """The method's lambda_min passed the paper's test, but lambda_checked proves its
        lifted point has an eigenvalue below -1e-4 (GTSAM only)."""
        return (self.lambda_checked is not None and self.lambda_min >= SUCCESS_LAMBDA
                and self.lambda_checked < SUCCESS_LAMBDA)

    @property
    def error(self) -> float:
        """Relative cost error (f - f*) / f* (the tables' "error", as a fraction)."""
        return (self.cost - self.optimum) / self.optimum

    @property
    def success(self) -> bool:
        """lambda_min >= -1e-4 or within 5% of the optimal cost (Shonan Sec. 5.2)."""
        return self.lambda_min >= SUCCESS_LAMBDA or self.error <= SUCCESS_RELATIVE_COST


# ---------------------------------------------------------------------------- problems
def table1_problem(path) -> Problem:
    """A SLAM benchmark as the Shonan paper's Table 1 read it: every measurement, kappa =
    1/sigma^2 on edges with isotropic rotation noise and 1 elsewhere (``weights="isotropic"``
    of :meth:`Problem.from_pose_graph`)."""
    return Problem.from_g2o(path, weights="isotropic")


def table2_problem(n: int, sigma: float, seed: int):
    """(problem, random initial rotations) of one trial: the cycle graph and the paper's
    random start, both seeded by ``seed``."""
    problem, _ = cycle_graph(n, sigma, seed=seed)
    return problem, random_start(n, seed)


def random_start(n: int, seed: int) -> np.ndarray:
    """The papers' random initial rotations for trial ``seed`` (angles uniform in (-pi, pi))."""
    return random_initialization(n, np.random.default_rng([seed, 1]))


def ravess_problem(path) -> tuple[Problem, np.ndarray]:
    """(problem, quaternion norms) of RAveSS Table 1: kappa = 1, the first measurement per
    pair; the norms (one per kept edge) are those of the file's quaternions as printed."""
    data = io.read_pose_graph(path)
    problem = Problem.from_pose_graph(data, weights="unit", duplicates="first")
    return problem, data.quaternion_norms[duplicate_mask(data.edges, "first")]


def ravess_objective(problem: Problem, R: np.ndarray, norms: np.ndarray | None = None) -> float:
    """RAveSS Table 1's f = -(d n + 2 sum tr(R~_ij R_j R_i^T)) at rotations R (its convention;
    in ours the trace is tr(R_j^T R_i R_ij)).

    With ``norms`` the measurement of each edge is the matrix the quaternion formula gives for
    the quaternion as printed, q = s q^ with s = |q|: M = (1 - s^2) I + s^2 R(q^) (each entry
    of the formula is quadratic in q and equals the identity's at q = 0); without, the
    re-normalized rotation R(q^), where f equals ``problem.ravess_objective_from_cost(problem.cost(R))``.
    """
    i, j = problem.edges.T
    measured = problem.rotations
    if norms is not None:
        s2 = (norms ** 2)[:, None, None]
        measured = (1 - s2) * np.eye(problem.d) + s2 * measured
    traces = np.einsum("mba,mbc,mca->m", R[j], R[i], measured)
    return -(problem.d * problem.n + 2 * float(traces.sum()))


# ---------------------------------------------------------------------------- solvers
def run_gtsam(problem: Problem, init: np.ndarray, *, p_min: int = P_MIN, p_max: int = 30,
              rtol: float = 1e-6,
              atol: float = 1e-14) -> tuple[Result, float, float, int, float]:
    """GTSAM 4.3's ``ShonanAveraging3.run(initial, p_min, p_max)`` from rotations ``init``
    (GTSAM lifts them to SO(p_min)), in :func:`shonan_gtsam.experiments.gtsam_peer.gtsam_parameters`,
    through :func:`~shonan_gtsam.experiments.gtsam_peer.gtsam_staircase` (the same calls as ``run``).

    Returns (result, lambda_min, seconds, p, lambda_checked): the rotations certified as every
    method's are (:func:`certify_rotations`), the lambda_min GTSAM reports at its last level
    p, the time of its staircase alone (its own eigenvalue test included; building the object
    excluded, as reading the problem is for ours), and :func:`lifted_lambda` of its last
    lifted point.
    """
    shonan = gtsam_from_problem(problem)
    start = time.perf_counter()
    run = gtsam_staircase(shonan, init, p_min, p_max)
    seconds = time.perf_counter() - start
    R = np.array([run.values.atRot3(k).matrix() for k in range(problem.n)])
    return (certify_rotations(problem, R, GTSAM, rtol=rtol, atol=atol), run.lambda_min,
            seconds, run.p, lifted_lambda(problem, run.lifted))


def lifted_lambda(problem: Problem, S: np.ndarray) -> float:
    """An upper bound on lambda_min(C(S)) of a lifted point S (n, p, d) (Shonan eq. 21): the
    Rayleigh quotient v^T C v / v^T v of our certificate's eigenvector. A value below -1e-4
    proves that an eigenvalue test passing S at that threshold was wrong."""
    L = problem.laplacian()
    C = certificate_matrix(L, lambda_blocks(problem, S, L))
    v = certify(problem, S, slack=-SUCCESS_LAMBDA * problem.d * problem.n, L=L).eigenvector
    v = v.ravel()
    return float(v @ (C @ v) / (v @ v))


def _start(method: str, start: np.ndarray, seed: int) -> dict:
    """solve() arguments of the paper's protocol for each method: its random start, and for
    the staircase the eigenpair at every level (lambda_min is reported)."""
    if method in PRESETS:   # Haar-random at p_min (Shonan Sec. 5)
        return dict(init="random", seed=seed, eigenpair=True)
    if method in ("LM", "BD"):
        return dict(init=start)                   # angles uniform in (-pi, pi)
    return {}


def run_method(problem: Problem, method: str, start: np.ndarray, seed: int, optimum: float, *,
               time_limit: float = 60.0, **ids) -> Trial:
    """One method (a solve() method or :data:`GTSAM`) from the trial's start, as a Trial
    against the optimal cost ``optimum``; ``ids`` are the Trial's n, sigma and dataset."""
    if method == GTSAM:
        result, lambda_min, seconds, p, lambda_checked = run_gtsam(problem, start)
        levels = ()
    else:
        lambda_checked = None
        options = _start(method, start, seed)
        if method == "BD":
            options["time_limit"] = time_limit
        result = solve(problem, method=method, **options)
        lambda_min, seconds, p = result.lambda_min, result.timings["total"], result.p
        levels = tuple((r.p, r.cost, r.lambda_min) for r in result.levels)
    return Trial(seed=seed, method=method, cost=result.cost, optimum=optimum,
                 lambda_min=lambda_min, certified=result.certified, status=result.status.name,
                 seconds=seconds, p=p, levels=levels, lambda_checked=lambda_checked, **ids)


# ---------------------------------------------------------------------------- protocols
def run_trial(n: int, sigma: float, seed: int, methods, *, time_limit: float = 60.0,
              optimum: Result | None = None) -> list[Trial]:
    """Each method on the seeded Table 2 trial, against C-RAveSS's certified closed-form
    optimum (``"C-RAveSS"`` may itself be one of the methods)."""
    problem, start = table2_problem(n, sigma, seed)
    optimum = solve(problem, method="C-RAveSS") if optimum is None else optimum
    return [run_method(problem, method, start, seed, optimum.cost, time_limit=time_limit,
                       n=n, sigma=sigma) for method in methods]


def run_trials(configs, methods, *, time_limit: float = 60.0, map=map) -> list[Trial]:
    """All trials of ``configs`` (iterable of (n, sigma, seed)); ``map`` may be a parallel
    map (e.g. a Dask client's), each call being independent and seeded."""
    def table2_trials(config):
        n, sigma, seed = config
        return run_trial(n, sigma, seed, methods, time_limit=time_limit)
    return [trial for trials in map(table2_trials, list(configs)) for trial in trials]


def dataset_trials(name: str, problem: Problem, seeds, methods, *, optimum: float,
                   time_limit: float = 60.0, map=map) -> list[Trial]:
    """App. C's protocol on one graph: each method from each seeded random start (Haar at
    p_min for the staircase presets, :func:`random_start` for LM, BD and GTSAM), against
    the certified optimal cost ``optimum``; ``map`` as in :func:`run_trials`."""
    def appendix_c_trials(seed):
        start = random_start(problem.n, seed)
        return [run_method(problem, method, start, seed, optimum, time_limit=time_limit,
                           n=problem.n, sigma=None, dataset=name) for method in methods]
    return [trial for trials in map(appendix_c_trials, list(seeds)) for trial in trials]


def summarize(trials: list[Trial]) -> list[dict]:
    """Per (dataset, n, sigma, method): relative error (%) and time averaged over the
    successful runs (the paper prints nan for both at 0% success, so it averaged over
    successes), the min and max time over successes (App. C), the time over all runs,
    success, certified and false-certificate fractions, runs, and the Shonan paper's Table 2
    (error %, time, success %) where it has the row."""
    groups: dict = {}
    for trial in trials:
        groups.setdefault((trial.dataset, trial.n, trial.sigma, trial.method), []).append(trial)
    rows = []
    for (dataset, n, sigma, method), group in groups.items():
        good = [t for t in group if t.success]
        times = [t.seconds for t in good]
        rows.append(dict(dataset=dataset, n=n, sigma=sigma, method=method, runs=len(group),
                         error=100 * float(np.mean([t.error for t in good])) if good else np.nan,
                         seconds=float(np.mean(times)) if good else np.nan,
                         seconds_min=min(times, default=np.nan),
                         seconds_max=max(times, default=np.nan),
                         seconds_all=float(np.mean([t.seconds for t in group])),
                         success=len(good) / len(group),
                         certified=float(np.mean([t.certified for t in group])),
                         false_certificates=float(np.mean([t.false_certificate
                                                           for t in group])),
                         paper=None if dataset else SHONAN_TABLE2.get((n, sigma), {}).get(method)))
    return rows
