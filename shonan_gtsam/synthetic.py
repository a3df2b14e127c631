"""Seeded synthetic problems: the papers' cycle graphs, random graphs, SLAM- and SfM-like graphs.

Every generator returns (Problem, ground-truth rotations (n, d, d)); measurements follow our
convention R_ij = R_i^T R_j E_ij with E_ij a random-axis rotation by an angle ~ N(0, sigma^2)
(Shonan Sec. 5.2 / Table 2, RAveSS Sec. 6 / Table 2); :func:`sfm_graph` also draws
E_ij = exp([w]x) with w ~ N(0, sigma^2 I_3) (``noise="isotropic"``).
"""

from __future__ import annotations

import numpy as np

from . import so
from .problem import Problem


def axis_angle_rotations(angles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotations (len(angles), 3, 3) about uniformly random axes by the given angles."""
    from scipy.spatial.transform import Rotation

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


def isotropic_noise_rotations(m: int, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """m rotations exp([w]x), w ~ N(0, sigma^2 I_3): isotropic Gaussian noise in the tangent
    space (angle |w| Maxwell-distributed, RMS angle sqrt(3) sigma)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(sigma * rng.standard_normal((m, 3))).as_matrix()


#: The inlier noise models of :func:`sfm_graph`.
NOISE_MODELS = ("axis-angle", "isotropic")


def random_initialization(n: int, rng: np.random.Generator) -> np.ndarray:
    """The papers' random initial rotations: random axes, angles uniform in (-pi, pi)."""
    return axis_angle_rotations(rng.uniform(-np.pi, np.pi, n), rng)


def _noise(m: int, sigma: float, d: int, rng, noise: str = "axis-angle") -> np.ndarray:
    """m perturbations of the noise model ``noise`` (:data:`NOISE_MODELS`)."""
    if noise == "isotropic":
        return isotropic_noise_rotations(m, sigma, rng)
    return noise_rotations(m, sigma, d, rng)


def _measure(truth, edges, sigma, rng, weights=None, noise: str = "axis-angle") -> Problem:
    d = truth.shape[-1]
    R = np.swapaxes(truth[edges[:, 0]], 1, 2) @ truth[edges[:, 1]]
    R = so.project_to_rotations(R @ _noise(len(edges), sigma, d, rng, noise))
    return Problem.from_arrays(edges, R, weights, keys=np.arange(len(truth)))


def cycle_graph(n: int, sigma: float, *, seed: int = 0) -> tuple[Problem, np.ndarray]:
    """n poses on a circular trajectory (R_i = Rz(2 pi i / n)), edges (i, i+1 mod n)."""
    from scipy.spatial.transform import Rotation

    if n < 3:
        raise ValueError("a cycle needs at least 3 poses")
    rng = np.random.default_rng(seed)
    truth = Rotation.from_euler("z", 2 * np.pi * np.arange(n)[:, None] / n).as_matrix()
    edges = np.stack([np.arange(n), (np.arange(n) + 1) % n], 1)
    return _measure(truth, edges, sigma, rng), truth


def random_graph(
    n: int, m: int, sigma: float, *, d: int = 3, seed: int = 0
) -> tuple[Problem, np.ndarray]:
    """Haar-random rotations; a random spanning tree plus m - (n - 1) distinct random edges."""
    if not n - 1 <= m <= n * (n - 1) // 2:
        raise ValueError(f"m must be between n - 1 = {n - 1} and n(n-1)/2 = {n * (n - 1) // 2}")
    rng = np.random.default_rng(seed)
    truth = so.random_rotations(n, d, rng)
    order = rng.permutation(n)
    parents = order[rng.integers(0, np.arange(1, n))]  # each node links to an earlier one
    tree = np.sort(np.stack([parents, order[1:]], 1), axis=1)
    pairs = {tuple(e) for e in tree.tolist()}
    while len(pairs) < m:
        i, j = sorted(rng.choice(n, 2, replace=False).tolist())
        pairs.add((i, j))
    return _measure(truth, np.array(sorted(pairs)), sigma, rng), truth


def slam_graph(
    n: int, d: int = 3, sigma: float = 0.05, *, closures: float = 1.0, seed: int = 0
) -> tuple[Problem, np.ndarray]:
    """SLAM-like: n poses on a lawnmower trajectory over a square grid (d = 2) or a stack of
    square layers (d = 3), the odometry chain (k, k + 1), and loop closures from each pose to
    the pose visited before it at the same place in the previous row (and, for d = 3, the
    previous layer), each kept with probability closures / (d - 1): about ``closures`` loop
    closures per pose, average degree ~ 2 + 2 closures (4 by default). Rotations are
    Haar-random (the graph, not the trajectory's headings, is what this family tests)."""
    if d not in (2, 3) or n < 2:
        raise ValueError(f"slam_graph needs d = 2 or 3 and n >= 2, got d = {d}, n = {n}")
    if not 0 <= closures <= d - 1:
        raise ValueError(f"closures must be in [0, {d - 1}], got {closures}")
    rng = np.random.default_rng(seed)
    w = int(np.ceil(n ** (1 / d)))
    k = np.arange(n)
    layer, place = np.divmod(k, w * w) if d == 3 else (np.zeros(n, int), k)
    row, step = np.divmod(place, w)
    column = np.where(row % 2 == 0, step, w - 1 - step)  # boustrophedon rows
    previous_row = (
        layer * w * w + (row - 1) * w + np.where((row - 1) % 2 == 0, column, w - 1 - column)
    )
    candidates = [np.stack([previous_row, k], 1)[row > 0]]
    if d == 3:
        candidates.append(np.stack([k - w * w, k], 1)[layer > 0])
    loops = np.concatenate(candidates)
    loops = loops[rng.random(len(loops)) < closures / (d - 1)]
    chain = np.stack([k[:-1], k[1:]], 1)
    edges = np.unique(np.concatenate([chain, loops]), axis=0)
    truth = so.random_rotations(n, d, rng)
    return _measure(truth, edges, sigma, rng), truth


def slam_pose_graph(
    n: int,
    d: int = 3,
    sigma: float = 0.05,
    sigma_t: float = 0.05,
    *,
    closures: float = 1.0,
    seed: int = 0,
):
    """The graph of :func:`slam_graph` with translations: pose k at its grid place
    (column, row[, layer]) with unit spacing, t~_ij = R_i^T (t_j - t_i) + e, e ~ N(0,
    sigma_t^2 I_d), and SE-Sync's weights of that noise, kappa = d / (2 tr Sigma_rot) with
    Sigma_rot = sigma^2 I_r (r = d(d-1)/2), tau = 1 / sigma_t^2. Returns (PoseProblem,
    rotations (n, d, d), translations (n, d)) of the truth."""
    from .poses import PoseProblem

    rotation_problem, truth = slam_graph(n, d, sigma, closures=closures, seed=seed)
    rng = np.random.default_rng([seed, 1])
    w = int(np.ceil(n ** (1 / d)))
    k = np.arange(n)
    layer, place = np.divmod(k, w * w)
    row, step = np.divmod(place, w)
    column = np.where(row % 2 == 0, step, w - 1 - step)
    position = np.stack([column, row, layer][:d], 1).astype(float)
    i, j = rotation_problem.edges.T
    measured = np.einsum("mba,mb->ma", truth[i], position[j] - position[i])
    measured += sigma_t * rng.standard_normal(measured.shape)
    m, r = len(i), so.dim(d)
    kappa = np.full(m, d / (2 * r * sigma**2))
    tau = np.full(m, 1 / sigma_t**2)
    problem = PoseProblem.from_arrays(
        rotation_problem.edges, rotation_problem.rotations, measured, kappa, tau, keys=np.arange(n)
    )
    return problem, truth, position


#: The outlier kinds of :func:`sfm_graph`.
OUTLIER_KINDS = ("uniform", "structured", "twisted", "consistent")


def sfm_graph(
    n: int,
    m: int,
    sigma: float,
    outlier_fraction: float,
    *,
    seed: int = 0,
    outliers: str = "uniform",
    noise: str = "axis-angle",
    return_outliers: bool = False,
):
    """SfM-like: cameras on a sphere looking at its centre, edges between cameras with
    overlapping views (:func:`view_graph`: the nearest pairs by viewing angle, kept
    connected, m edges), and a fraction of the measurements replaced by outliers.

    ``noise`` (:data:`NOISE_MODELS`): ``"axis-angle"`` a random axis and an angle
    ~ N(0, sigma^2) (:func:`noise_rotations`), ``"isotropic"`` w ~ N(0, sigma^2 I_3)
    (:func:`isotropic_noise_rotations`); outliers of the structured kinds carry the same noise.

    ``outliers="uniform"``: Haar-random rotations. ``"structured"``: a symmetric scene, each
    outlier measurement made as if camera j stood at its mirror image F R_j (F the rotation by
    pi about the world z axis, the symmetry axis): the outliers agree with each other and
    with F. ``"twisted"``: the twisted pair of the essential matrix, camera j turned by pi
    about the baseline b = (c_j - c_i) / |c_j - c_i| of the camera centres,
    R_ij = R_i^T (2 b b^T - I) R_j. ``"consistent"``: the outliers agree with a second,
    Haar-random set of camera rotations S, R_ij = S_i^T S_j (cycle-consistent among
    themselves). ``return_outliers=True`` adds the (m,) boolean mask of the outlier edges to
    the returned tuple.
    """
    if not 0 <= outlier_fraction < 1:
        raise ValueError("outlier_fraction must be in [0, 1)")
    if outliers not in OUTLIER_KINDS:
        raise ValueError(f"outliers must be one of {OUTLIER_KINDS}, got {outliers!r}")
    if noise not in NOISE_MODELS:
        raise ValueError(f"noise must be one of {NOISE_MODELS}, got {noise!r}")
    rng = np.random.default_rng(seed)
    centres = rng.standard_normal((n, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    z = -centres  # optical axis towards the centre
    x = np.cross(z, rng.standard_normal((n, 3)))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    truth = np.stack([x, np.cross(z, x), z], axis=2)  # columns: camera axes in the world
    edges = view_graph(z, m)
    problem = _measure(truth, edges, sigma, rng, noise=noise)
    bad = rng.random(len(edges)) < outlier_fraction
    R = problem.rotations.copy()
    i, j = edges[bad].T
    if outliers == "uniform":
        R[bad] = so.random_rotations(int(bad.sum()), 3, rng)
    elif outliers == "consistent":
        S = so.random_rotations(n, 3, rng)
        R[bad] = np.swapaxes(S[i], 1, 2) @ S[j]
    else:
        if outliers == "structured":
            turn = np.diag([-1.0, -1.0, 1.0])
        else:
            b = centres[j] - centres[i]
            b /= np.linalg.norm(b, axis=1, keepdims=True)
            turn = 2 * b[:, :, None] * b[:, None, :] - np.eye(3)
        wrong = np.swapaxes(truth[i], 1, 2) @ turn @ truth[j]
        R[bad] = so.project_to_rotations(wrong @ _noise(len(i), sigma, 3, rng, noise))
    noisy = Problem(problem.edges, R, problem.weights, problem.keys)
    return (noisy, truth, bad) if return_outliers else (noisy, truth)


def view_graph(axes: np.ndarray, m: int) -> np.ndarray:
    """Edges (max(m, n - 1), 2), i < j, lexicographically sorted, of cameras with optical
    axes ``axes`` (n, 3) (unit vectors): the minimum spanning tree of the viewing angles
    arccos(z_i . z_j) plus the nearest pairs by viewing angle not in the tree (ties by
    (i, j)), as many as make m edges (all pairs when m >= n(n - 1)/2).

    No n x n array: the chord |z_i - z_j| is monotone in the angle, so the m nearest pairs
    are the pairs within the chord radius r of a k-d tree query, r the m-th smallest
    distance among the k = ceil(2m/n) nearest neighbours of every camera (at least m
    distinct pairs, so r bounds the m-th smallest of all pairs); and the minimum spanning
    tree of all pairs lies in the spherical Delaunay triangulation, the faces of the
    convex hull of the axes (the MST is a subgraph of the Delaunay graph), whose ~3n edges
    (with the k-nearest-neighbour edges, for cameras the hull leaves coplanar) are the
    candidates of a sparse MST. O(n log n + m log m) time, O(n + m) memory.
    """
    from scipy.spatial import cKDTree

    n = len(axes)
    if n < 2:
        raise ValueError(f"a view graph needs at least 2 cameras, got {n}")
    m = min(m, n * (n - 1) // 2)
    tree = cKDTree(axes)
    k = max(1, min(n - 1, -(-2 * m // n)))
    distances, neighbours = tree.query(axes, list(range(1, k + 2)))
    own = np.repeat(np.arange(n), k + 1).reshape(n, k + 1)
    near = neighbours != own
    knn = _codes(own[near], neighbours[near], n)
    first = _first_of_each(knn)
    codes = knn[first]
    radius = np.partition(distances[near][first], m - 1)[m - 1] if m > 0 else 0.0
    hull = _hull_edges(axes)
    spanning = _spanning_tree(axes, np.concatenate([codes, _codes(hull[:, 0], hull[:, 1], n)]))
    extra = m - len(spanning)
    if extra > 0:
        pairs = tree.query_pairs(radius * (1 + 1e-6) + 1e-300, output_type="ndarray")
        angle, pairs = _angles(axes, pairs), _codes(pairs[:, 0], pairs[:, 1], n)
        pairs = pairs[np.lexsort((pairs, angle))[:m]]
        new = ~np.isin(pairs, spanning)
        last = np.searchsorted(np.cumsum(new), extra)  # the extra-th pair not in the tree
        spanning = np.sort(np.concatenate([spanning, pairs[: last + 1][new[: last + 1]]]))
    return np.stack(np.divmod(spanning, n), 1)


def _codes(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """min(i, j) n + max(i, j) (int64) of the pairs: sorting the codes sorts the pairs."""
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    return np.minimum(i, j) * n + np.maximum(i, j)


def _first_of_each(values: np.ndarray) -> np.ndarray:
    """Indices of the first occurrence of each distinct value, in increasing value order
    (``np.unique(values, return_index=True)[1]`` by a stable sort: numpy's hashing unique
    is ~10x slower on 10^7 integers)."""
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    return order[np.r_[True, ordered[1:] != ordered[:-1]]]


def _angles(axes: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Viewing angles arccos(z_i . z_j) of the pairs (k, 2)."""
    return np.arccos(np.clip(np.einsum("ij,ij->i", axes[pairs[:, 0]], axes[pairs[:, 1]]), -1, 1))


def _hull_edges(axes: np.ndarray) -> np.ndarray:
    """The edges (k, 2) of the convex hull's triangles (all pairs below 5 cameras, where
    the hull is degenerate)."""
    n = len(axes)
    if n < 5:
        return np.stack(np.triu_indices(n, 1), 1)
    from scipy.spatial import ConvexHull

    faces = ConvexHull(axes).simplices
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [0, 2]]])


def _spanning_tree(axes: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """The minimum spanning tree (sorted pair codes, :func:`_codes`) of the viewing angles
    over the candidate pairs (codes), which must contain it."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import minimum_spanning_tree

    n = len(axes)
    pairs = np.stack(np.divmod(candidates[_first_of_each(candidates)], n), 1)
    weights = _angles(axes, pairs) + 1e-9  # 0 would mean "no edge"
    graph = coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    tree = minimum_spanning_tree(graph.tocsr()).tocoo()
    if tree.nnz != n - 1:
        raise RuntimeError(
            f"the view graph's candidate edges leave {n - tree.nnz} "
            "components (cameras in a degenerate position)"
        )
    return np.sort(_codes(tree.row, tree.col, n))
