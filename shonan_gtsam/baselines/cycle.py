"""C-RAveSS: the closed-form optimum of rotation averaging on a cycle graph (RAveSS Thm 4).

In our convention (R_ij ~ R_i^T R_j), walk the cycle 0 -> 1 -> ... -> n-1 -> 0 with the
measurements M_k of its edges (transposed where an edge is stored against the walk), let
C_k = M_0 M_1 ... M_{k-1} (C_0 = I) and the cycle error E = C_n. The change of variables
R_k = Y_k C_k turns every edge but the last into an identity measurement and the last into E
(RAveSS Lemma 3, eq. 35-37), whose optimum spreads the error evenly (Thm 2):
Y_k = E_0^{-k} with E_0 = E^{1/n} the principal n-th root (eq. 38 with E_0 the n-th root of
the cycle error). Other roots (angle (gamma + 2 pi l) / n) give the other stationary points.

The closed form holds for equal weights (the papers' protocol); with unequal weights the
error does not spread evenly and this raises.
"""

from __future__ import annotations

import time

import numpy as np

from ..certificate import certify_rotations
from ..problem import Problem


def cycle_order(problem: Problem):
    """(nodes in walk order, edge index of each step, whether it is stored reversed).

    Raises ValueError unless the graph is a single cycle: connected, n = m >= 3, every node
    of degree 2 (repeated pairs are not a cycle)."""
    n, m = problem.n, problem.m
    degree = np.bincount(problem.edges.ravel(), minlength=n)
    if m != n or n < 3 or np.any(degree != 2):
        raise ValueError(
            f"C-RAveSS needs a cycle graph (every node of degree 2, m = n >= 3); "
            f"got n = {n}, m = {m}, degrees {sorted(set(degree.tolist()))}"
        )
    incident: list[list[int]] = [[] for _ in range(n)]
    for index, (i, j) in enumerate(problem.edges.tolist()):
        incident[i].append(index)
        incident[j].append(index)
    nodes, steps, reversed_ = [0], [], []
    previous = None
    for _ in range(n):
        here = nodes[-1]
        edge = incident[here][0] if incident[here][0] != previous else incident[here][1]
        i, j = problem.edges[edge]
        steps.append(edge)
        reversed_.append(bool(i != here))
        nodes.append(int(j if i == here else i))
        previous = edge
    if nodes[-1] != 0 or len(set(nodes[:-1])) != n:
        raise ValueError("C-RAveSS needs a single cycle through every node")
    return np.array(nodes[:-1]), np.array(steps), np.array(reversed_)


def solve_cycle(problem: Problem, *, rtol: float = 1e-6, atol: float = 1e-14):
    """The global optimum of a 3D cycle graph in closed form, with its certificate."""
    from scipy.spatial.transform import Rotation

    start = time.perf_counter()
    if problem.d != 3:
        raise ValueError("C-RAveSS is derived for SO(3)")
    if not np.allclose(problem.weights, problem.weights[0], rtol=0, atol=0):
        raise ValueError("C-RAveSS needs equal weights on all edges")
    nodes, steps, reversed_ = cycle_order(problem)
    M = problem.rotations[steps].copy()
    M[reversed_] = np.swapaxes(M[reversed_], 1, 2)
    n = problem.n
    C = np.empty((n + 1, 3, 3))
    C[0] = np.eye(3)
    for k in range(n):  # sequential product: n 3x3 products
        C[k + 1] = C[k] @ M[k]
    root = Rotation.from_matrix(C[n]).as_rotvec() / n
    Y = Rotation.from_rotvec(-np.arange(n)[:, None] * root).as_matrix()
    R = np.empty((n, 3, 3))
    R[nodes] = Y @ C[:n]
    return certify_rotations(
        problem, R, "C-RAveSS", rtol=rtol, atol=atol, seconds=time.perf_counter() - start
    )
