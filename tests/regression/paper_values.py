"""The papers' published values, as printed: the Shonan paper's Tables 1-3 and App. C Tables
4-7 (Dellaert et al., ECCV 2020) and the RAveSS paper's Tables 1 and 2 (Moreira et al., ICCV
2021). The regression tests check our results against them; the lab (``shonan bench paper``,
benchmarks/shonan_bench/paper.py) prints them beside its own runs. How each table's problem
is built and what its columns mean: the docstring of ``shonan_bench.paper``."""

#: Shonan paper, Table 1 (registry name -> row): relaxation rank p at termination, lambda_min,
#: f_SDP (GTSAM's 0.5 sum kappa ||.||^2) and the two time columns as printed ("opt." and
#: "min. eig."; the second always slightly exceeds the first, so it may be the total). The
#: extracted text lost the torus row (only an unlabelled "-2.560e-4" survives), so torus3D
#: has no published values here.
SHONAN_TABLE1 = {
    "smallGrid3D": dict(
        n=125,
        m=297,
        p=5,
        lambda_min=-9.048e-6,
        f_sdp=4.850e2,
        seconds_opt=2.561e-1,
        seconds_eig=2.613e-1,
    ),
    "sphere2500": dict(
        n=2500,
        m=4949,
        p=6,
        lambda_min=-1.679e-4,
        f_sdp=5.024e0,
        seconds_opt=1.478e1,
        seconds_eig=1.593e1,
    ),
    "parking-garage": dict(
        n=1661,
        m=6275,
        p=5,
        lambda_min=1.176e-4,
        f_sdp=2.043e-1,
        seconds_opt=1.351e1,
        seconds_eig=1.420e1,
    ),
    "cubicle": dict(
        n=5750,
        m=16869,
        p=5,
        lambda_min=-9.588e-5,
        f_sdp=3.129e1,
        seconds_opt=1.148e2,
        seconds_eig=1.208e2,
    ),
    "torus3D": dict(
        n=5000, m=9048, p=None, lambda_min=None, f_sdp=None, seconds_opt=None, seconds_eig=None
    ),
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
    "reichstag": (
        71,
        2554,
        {"SA": (0.000, 0.197, 100), "BD": (0.000, 0.247, 100), "LM": (0.001, 0.085, 80)},
    ),
    "pantheon_interior": (
        186,
        10000,
        {"SA": (0.000, 0.971, 100), "BD": (0.000, 1.823, 100), "LM": (0.001, 0.313, 100)},
    ),
}

NAN = float("nan")

#: Shonan paper, App. C Tables 4-7 (YFCC, 10 random initializations): table -> dataset ->
#: (n, m, method -> (error %, min s, avg s, max s, success %)). NAN where the paper prints
#: nan; None where the extracted text lost the number (Table 5's max column and many of
#: Table 7's min and avg columns are illegible).
SHONAN_YFCC = {
    4: {
        "statue_of_liberty_1": (
            19,
            54,
            {
                "SA": (0.0, 0.038, 0.313, 1.211, 100),
                "SL": (0.0, 0.010, 0.219, 0.901, 100),
                "S3": (NAN, NAN, NAN, NAN, 0),
                "S4": (0.001, 0.009, 0.016, 0.019, 30),
                "S5": (0.001, 0.010, 0.018, 0.022, 40),
                "SK": (-0.0, 0.008, 0.108, 0.459, 100),
            },
        ),
        "natural_history_museum_london": (
            30,
            274,
            {
                "SA": (0.0, 0.019, 0.036, 0.049, 100),
                "SL": (0.0, 0.011, 0.021, 0.068, 100),
                "S3": (0.0, 0.010, 0.013, 0.015, 60),
                "S4": (0.0, 0.011, 0.016, 0.021, 100),
                "S5": (0.0, 0.009, 0.014, 0.018, 100),
                "SK": (-0.0, 0.021, 0.022, 0.024, 100),
            },
        ),
        "statue_of_liberty_2": (
            39,
            156,
            {
                "SA": (0.0, 0.030, 0.063, 0.094, 100),
                "SL": (0.001, 0.011, 0.034, 0.060, 100),
                "S3": (0.0, 0.010, 0.028, 0.046, 40),
                "S4": (0.0, 0.011, 0.024, 0.047, 100),
                "S5": (0.0, 0.010, 0.030, 0.057, 100),
                "SK": (0.0, 0.019, 0.050, 0.113, 100),
            },
        ),
        "taj_mahal_entrance": (
            42,
            1272,
            {
                "SA": (0.0, 0.071, 0.117, 0.165, 100),
                "SL": (0.0, 0.032, 0.043, 0.062, 100),
                "S3": (0.0, 0.037, 0.046, 0.063, 80),
                "S4": (0.0, 0.033, 0.042, 0.051, 100),
                "S5": (0.0, 0.032, 0.037, 0.039, 100),
                "SK": (-0.0, 0.070, 0.081, 0.092, 100),
            },
        ),
        "sistine_chapel_ceiling_1": (
            49,
            1754,
            {
                "SA": (0.0, 0.102, 0.173, 0.246, 100),
                "SL": (0.0, 0.064, 0.085, 0.108, 100),
                "S3": (0.0, 0.057, 0.073, 0.087, 60),
                "S4": (0.0, 0.072, 0.121, 0.293, 100),
                "S5": (0.0, 0.064, 0.083, 0.095, 100),
                "SK": (-0.0, 0.102, 0.116, 0.130, 100),
            },
        ),
    },
    5: {
        "sistine_chapel_ceiling_2": (
            51,
            1670,
            {
                "SA": (0.0, 0.101, 0.162, None, None),
                "SL": (0.0, 0.065, 0.115, None, 100),
                "S3": (0.0, 0.076, 0.081, None, 50),
                "SK": (-0.0, 0.097, 0.127, None, 100),
            },
        ),
        "milan_cathedral": (
            69,
            2782,
            {
                "SA": (0.0, 0.175, 0.203, None, 100),
                "SL": (0.0, 0.078, 0.092, None, 100),
                "SK": (-0.0, 0.170, 0.190, None, 100),
            },
        ),
        "reichstag": (
            71,
            2554,
            {
                "SA": (0.0, 0.166, 0.291, None, 100),
                "SL": (0.0, 0.073, 0.084, None, 100),
                "SK": (-0.0, 0.179, 0.193, None, 100),
            },
        ),
        "piazza_dei_miracoli": (
            74,
            3456,
            {
                "SA": (0.0, 0.261, 0.353, None, 100),
                "SL": (0.0, 0.092, 0.119, None, 100),
                "S3": (0.0, 0.102, 0.119, None, 90),
                "SK": (-0.0, 0.260, 0.344, None, 100),
            },
        ),
        "ruins_of_st_pauls": (
            82,
            4998,
            {
                "SA": (0.0, 0.337, 0.426, None, 100),
                "SL": (0.0, 0.149, 0.173, None, 100),
                "SK": (-0.0, 0.372, 0.450, None, 100),
            },
        ),
        "mount_rushmore": (
            83,
            4012,
            {
                "SA": (0.0, 0.264, 0.366, None, 100),
                "SL": (0.0, 0.105, 0.123, None, 100),
                "SK": (-0.0, 0.263, 0.306, None, 100),
            },
        ),
        "london_bridge_3": (
            88,
            1500,
            {
                "SA": (0.0, 0.113, 0.141, None, 100),
                "SL": (0.0, 0.050, 0.070, None, 100),
                "S3": (0.0, 0.052, 0.066, None, 90),
                "SK": (-0.0, 0.115, 0.128, None, 100),
            },
        ),
        "palace_of_versailles_chapel": (
            91,
            3964,
            {
                "SA": (0.0, 0.296, 0.319, None, 100),
                "SL": (0.0, 0.102, 0.118, None, 100),
                "SK": (-0.0, 0.291, 0.313, None, 100),
            },
        ),
        "pieta_michelangelo": (
            93,
            7728,
            {
                "SA": (0.0, 0.540, 0.709, None, 100),
                "SL": (0.0, 0.194, 0.220, None, 100),
                "SK": (-0.0, 0.538, 0.559, None, 100),
            },
        ),
        "blue_mosque_interior_2": (
            95,
            2288,
            {
                "SA": (0.0, 0.169, 0.220, None, 100),
                "SL": (0.0, 0.075, 0.149, None, 100),
                "S3": (0.0, 0.087, 0.106, None, 90),
                "SK": (-0.0, 0.172, 0.200, None, 100),
            },
        ),
        "st_vitus_cathedral": (
            97,
            8334,
            {
                "SA": (0.0, 0.592, 0.909, None, 100),
                "SL": (0.0, 0.250, 0.291, None, 100),
                "S3": (0.0, 0.252, 0.298, None, 90),
                "SK": (-0.0, 0.571, 0.650, None, 100),
            },
        ),
    },
    6: {
        "big_ben_1": (
            101,
            1880,
            {
                "SA": (0.0, 0.196, 4.084, 30.563, 100),
                "SL": (0.0, 0.080, 0.348, 1.285, 100),
                "S3": (0.0, 0.105, 0.127, 0.199, 70),
                "S4": (0.0, 0.090, 0.118, 0.172, 60),
                "S5": (0.0, 0.077, 0.140, 0.197, 80),
                "SK": (0.0, 0.185, 1.001, 5.572, 100),
            },
        ),
        "london_bridge_2": (
            106,
            2742,
            {
                "SA": (0.0, 0.220, 0.351, 1.218, 100),
                "SL": (0.0, 0.091, 0.114, 0.136, 100),
                "SK": (-0.0, 0.222, 0.243, 0.264, 100),
            },
        ),
        "palazzo_pubblico": (
            112,
            4420,
            {
                "SA": (0.0, 0.331, 0.373, 0.427, 100),
                "SL": (0.0, 0.155, 0.262, 0.926, 100),
                "SK": (-0.0, 0.340, 0.382, 0.442, 100),
            },
        ),
        "london_bridge_1": (
            118,
            5690,
            {
                "SA": (0.0, 0.416, 0.472, 0.543, 100),
                "SL": (0.0, 0.168, 0.203, 0.285, 100),
                "SK": (-0.0, 0.423, 0.469, 0.536, 100),
            },
        ),
        "national_gallery_london": (
            124,
            2160,
            {
                "SA": (0.0, 0.186, 0.233, 0.351, 100),
                "SL": (0.0, 0.089, 0.107, 0.131, 100),
                "SK": (-0.0, 0.179, 0.210, 0.246, 100),
            },
        ),
        "lincoln_memorial": (
            127,
            3516,
            {
                "SA": (0.0, 0.324, 0.374, 0.548, 100),
                "SL": (0.0, 0.119, 0.135, 0.185, 100),
                "SK": (-0.0, 0.259, 0.301, 0.329, 100),
            },
        ),
        "grand_central_terminal_new_york": (
            132,
            5880,
            {
                "SA": (0.0, 0.414, 0.584, 1.043, 100),
                "SL": (0.0, 0.187, 0.220, 0.291, 100),
                "SK": (-0.0, 0.528, 0.586, 0.661, 100),
            },
        ),
        "paris_opera_2": (
            133,
            10778,
            {
                "SA": (0.0, 0.809, 0.888, 0.982, 100),
                "SL": (0.0, 0.341, 0.395, 0.478, 100),
                "SK": (-0.0, 0.837, 0.906, 1.058, 100),
            },
        ),
    },
    7: {
        "st_peters_basilica_interior_2": (
            173,
            11688,
            {
                "SA": (0.0, 0.948, 1.165, 1.738, 100),
                "SL": (0.0, 0.557, 0.713, 0.897, 100),
                "S3": (0.0, 0.531, 0.587, 0.715, 80),
            },
        ),
        "pantheon_interior": (
            186,
            10000,
            {
                "SA": (0.0, 0.852, 1.001, 1.570, 100),
                "SL": (0.0, 0.449, 0.509, 0.623, 100),
                "S3": (0.0, 0.455, 0.530, 0.642, 100),
            },
        ),
        "florence_cathedral_dome_interior_1": (
            213,
            31040,
            {
                "SA": (0.0, 2.435, 2.848, 3.226, 100),
                "SL": (0.0, 1.869, 2.170, 2.499, 100),
                "S3": (0.0, None, 2.209, 2.814, 100),
            },
        ),
        "paris_opera_1": (
            254,
            45754,
            {
                "SA": (0.0, 3.673, 4.145, 4.467, 100),
                "SL": (0.0, None, None, 2.677, 100),
                "S3": (0.0, 1.683, 2.104, 2.510, 100),
            },
        ),
        "pike_place_market": (
            265,
            53242,
            {
                "SA": (0.0, 4.437, 5.255, 7.285, 100),
                "SL": (0.0, None, None, 3.400, 100),
                "S3": (0.0, 2.122, 2.246, 2.384, 100),
            },
        ),
        "blue_mosque_interior_1": (
            272,
            40292,
            {
                "SA": (0.0, None, 4.153, 4.964, 100),
                "SL": (0.0, None, None, 2.991, 100),
                "S3": (0.0, None, 2.997, 3.645, 100),
            },
        ),
        "notre_dame_rosary_window": (
            326,
            93104,
            {
                "SA": (0.0, None, None, 10.515, 100),
                "SL": (0.0, None, None, 4.690, 100),
                "S3": (0.0, None, 4.326, 5.012, 100),
            },
        ),
        "british_museum": (
            344,
            45450,
            {
                "SA": (0.0, None, 4.851, 7.846, 100),
                "SL": (0.0, None, 2.558, 3.400, 100),
                "S3": (0.0, None, 2.558, 3.911, 100),
            },
        ),
        "palace_of_westminster": (
            345,
            11522,
            {
                "SA": (0.0, None, 1.480, 1.692, 100),
                "SL": (0.0, None, None, 1.242, 100),
                "S3": (0.0, None, 1.038, 2.397, 100),
            },
        ),
        "louvre": (
            367,
            26656,
            {
                "SA": (0.0, None, 3.141, 3.709, 100),
                "SL": (0.0, None, None, 3.265, 100),
                "S3": (0.0, None, 2.058, 2.495, 100),
            },
        ),
        "st_peters_basilica_interior_1": (
            365,
            55024,
            {
                "SA": (0.0, None, 5.654, 6.295, 100),
                "SL": (0.0, None, None, 4.995, 100),
                "S3": (0.0, None, 4.169, 4.728, 100),
            },
        ),
        "st_pauls_cathedral": (
            370,
            83060,
            {
                "SA": (0.0, None, 7.861, 8.384, 100),
                "SL": (0.0, None, None, 4.373, 100),
                "S3": (0.0, None, 4.176, 6.689, 100),
            },
        ),
        "westminster_abbey_1": (
            501,
            38863,
            {
                "SA": (0.0, None, 4.582, 4.957, 100),
                "SL": (0.0, None, None, 2.710, 100),
                "S3": (0.0, None, 2.693, 3.385, 100),
            },
        ),
        "pantheon_exterior": (
            720,
            49256,
            {
                "SA": (0.0, None, None, 11.202, 100),
                "SL": (0.0, None, None, 6.765, 100),
                "S3": (0.0, 4.091, 4.945, 6.156, 100),
            },
        ),
    },
}

#: RAveSS paper, Table 1 (registry name -> row): its dataset label, n, m (pairs kept), f*
#: and RAveSS's time; Shonan's and SE-Sync's |lambda_0|, delta* = f* - f (orders of
#: magnitude) and time. Grid3D and Rim are not in the shared datasets.
RAVESS_TABLE1 = {
    "smallGrid3D": dict(
        label="SmallGrid",
        n=125,
        m=297,
        f_star=-2118.202,
        seconds=0.02,
        sa=(1e-7, -1e-4, 0.55),
        sesync=(1e-8, -1e-5, 0.09),
    ),
    "parking-garage": dict(
        label="Garage",
        n=1661,
        m=6275,
        f_star=-42632.998,
        seconds=0.06,
        sa=(1e-5, -1e-1, 24.5),
        sesync=(1e-14, -1e-10, 0.99),
    ),
    "sphere_bignoise_vertex3": dict(
        label="Sphere",
        n=2200,
        m=8647,
        f_star=-56981.692,
        seconds=0.36,
        sa=(1e-7, -1e-3, 30.1),
        sesync=(1e-9, -1e-5, 2.79),
    ),
    "torus3D": dict(
        label="Torus3D",
        n=5000,
        m=9048,
        f_star=-69227.058,
        seconds=0.35,
        sa=(1e-6, -1e-2, 98.8),
        sesync=(1e-9, -1e-5, 3.86),
    ),
    "cubicle": dict(
        label="Cubicle",
        n=5750,
        m=12486,
        f_star=-92163.079,
        seconds=0.46,
        sa=(1e-5, -1e-2, 96.8),
        sesync=(1e-8, -1e-4, 2.49),
    ),
    "grid3D": dict(
        label="Grid3D",
        n=8000,
        m=22236,
        f_star=-157206.257,
        seconds=1.78,
        sa=(1e-7, -1e-2, 154.54),
        sesync=(1e-9, -1e-4, 11.69),
    ),
    "rim": dict(
        label="Rim",
        n=10195,
        m=22251,
        f_star=-164037.930,
        seconds=5.92,
        sa=(1e-5, -1e-1, 221.63),
        sesync=(1e-12, -1e-7, 8.73),
    ),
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
