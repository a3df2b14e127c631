"""Seeded synthetic problems: the papers' cycle graphs, random graphs, SfM-like graphs.

Every generator returns (Problem, ground-truth rotations (n, d, d)); measurements follow our
convention R_ij = R_i^T R_j E_ij with E_ij a random-axis rotation by an angle ~ N(0, sigma^2)
(Shonan Sec. 5.2 / Table 2, RAveSS Sec. 6 / Table 2).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from . import so
from .problem import Problem


def axis_angle_rotations(angles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotations (len(angles), 3, 3) about uniformly random axes by the given angles."""
    axes = rng.standard_normal((len(angles), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return Rotation.from_rotvec(axes * np.asarray(angles)[:, None]).as_matrix()


def noise_rotations(m: int, sigma: float, d: int, rng: np.random.Generator) -> np.ndarray:
    """m perturbations: random axis (3D) or sign (2D), angle ~ N(0, sigma^2)."""
    angles = sigma * rng.standard_normal(m)
    if d == 3:
        return axis_angle_rotations(angles, rng)
    if d == 2:
        c, s = np.cos(angles), np.sin(angles)
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], 1)
    raise ValueError(f"noise is defined for d = 2 or 3, got {d}")


def random_initialization(n: int, rng: np.random.Generator) -> np.ndarray:
    """The papers' random initial rotations: random axes, angles uniform in (-pi, pi)."""
    return axis_angle_rotations(rng.uniform(-np.pi, np.pi, n), rng)


def _measure(truth, edges, sigma, rng, weights=None) -> Problem:
    d = truth.shape[-1]
    R = np.swapaxes(truth[edges[:, 0]], 1, 2) @ truth[edges[:, 1]]
    R = so.project_to_rotations(R @ noise_rotations(len(edges), sigma, d, rng))
    return Problem.from_arrays(edges, R, weights, keys=np.arange(len(truth)))


def cycle_graph(n: int, sigma: float, *, seed: int = 0) -> tuple[Problem, np.ndarray]:
    """n poses on a circular trajectory (R_i = Rz(2 pi i / n)), edges (i, i+1 mod n)."""
    if n < 3:
        raise ValueError("a cycle needs at least 3 poses")
    rng = np.random.default_rng(seed)
    truth = Rotation.from_euler("z", 2 * np.pi * np.arange(n)[:, None] / n).as_matrix()
    edges = np.stack([np.arange(n), (np.arange(n) + 1) % n], 1)
    return _measure(truth, edges, sigma, rng), truth


def random_graph(n: int, m: int, sigma: float, *, d: int = 3,
                 seed: int = 0) -> tuple[Problem, np.ndarray]:
    """Haar-random rotations; a random spanning tree plus m - (n - 1) distinct random edges."""
    if not n - 1 <= m <= n * (n - 1) // 2:
        raise ValueError(f"m must be between n - 1 = {n - 1} and n(n-1)/2 = {n * (n - 1) // 2}")
    rng = np.random.default_rng(seed)
    truth = so.random_rotations(n, d, rng)
    order = rng.permutation(n)
    parents = order[rng.integers(0, np.arange(1, n))]        # each node links to an earlier one
    tree = np.sort(np.stack([parents, order[1:]], 1), axis=1)
    pairs = {tuple(e) for e in tree.tolist()}
    while len(pairs) < m:
        i, j = sorted(rng.choice(n, 2, replace=False).tolist())
        pairs.add((i, j))
    return _measure(truth, np.array(sorted(pairs)), sigma, rng), truth


#: The outlier kinds of :func:`sfm_graph`.
OUTLIER_KINDS = ("uniform", "structured")


def sfm_graph(n: int, m: int, sigma: float, outlier_fraction: float, *, seed: int = 0,
              outliers: str = "uniform", return_outliers: bool = False):
    """SfM-like: cameras on a sphere looking at its centre, edges between cameras with
    overlapping views (the m nearest pairs by viewing angle, kept connected), and a
    fraction of the measurements replaced by outliers.

    ``outliers="uniform"``: Haar-random rotations. ``"structured"``: a symmetric scene, each
    outlier measurement made as if camera j stood at its mirror image F R_j (F the rotation by
    pi about the world z axis, the symmetry axis), with the same noise as the inliers: the
    outliers agree with each other and with F. ``return_outliers=True`` adds the (m,) boolean
    mask of the outlier edges to the returned tuple.
    """
    if not 0 <= outlier_fraction < 1:
        raise ValueError("outlier_fraction must be in [0, 1)")
    if outliers not in OUTLIER_KINDS:
        raise ValueError(f"outliers must be one of {OUTLIER_KINDS}, got {outliers!r}")
    rng = np.random.default_rng(seed)
    centres = rng.standard_normal((n, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    z = -centres                                          # optical axis towards the centre
    x = np.cross(z, rng.standard_normal((n, 3)))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    truth = np.stack([x, np.cross(z, x), z], axis=2)      # columns: camera axes in the world
    angle = np.arccos(np.clip(z @ z.T, -1, 1))
    i, j = np.triu_indices(n, 1)
    nearest = np.argsort(angle[i, j], kind="stable")
    tree = _spanning_tree(n, angle)
    pairs = {tuple(e) for e in tree}
    for k in nearest:
        if len(pairs) >= m:
            break
        pairs.add((int(i[k]), int(j[k])))
    edges = np.array(sorted(pairs))
    problem = _measure(truth, edges, sigma, rng)
    bad = rng.random(len(edges)) < outlier_fraction
    R = problem.rotations.copy()
    if outliers == "uniform":
        R[bad] = so.random_rotations(int(bad.sum()), 3, rng)
    else:
        i, j = edges[bad].T
        mirrored = np.swapaxes(truth[i], 1, 2) @ np.diag([-1.0, -1.0, 1.0]) @ truth[j]
        R[bad] = so.project_to_rotations(mirrored @ noise_rotations(len(i), sigma, 3, rng))
    noisy = Problem(problem.edges, R, problem.weights, problem.keys)
    return (noisy, truth, bad) if return_outliers else (noisy, truth)


def _spanning_tree(n: int, distance: np.ndarray) -> list[tuple[int, int]]:
    from scipy.sparse.csgraph import minimum_spanning_tree

    tree = minimum_spanning_tree(distance + 1e-9).tocoo()
    return [tuple(sorted((int(a), int(b)))) for a, b in zip(tree.row, tree.col)]
