"""SE-Sync's pose-graph model and certificate (Rosen, Carlone, Bandeira, Leonard, IJRR 2019), to
compare a GTSAM pose-graph optimum with SE-Sync's certified SE(3) optimum.

**Objective.** For measurements (R~_ij, t~_ij) SE-Sync minimizes

    F(R, t) = sum kappa_ij ||R_j - R_i R~_ij||_F^2 + tau_ij ||t_j - t_i - R_i t~_ij||^2,

with kappa = 3 / (2 tr Sigma_rot) and tau = 3 / tr Sigma_t, Sigma_rot and Sigma_t the inverses
of the rotation and translation blocks of each edge's information (SE-Sync's g2o reader).

**In GTSAM's convention.** A ``BetweenFactorPose3`` with the isotropic blocks
sigma_rot^2 = 1 / (2 kappa), sigma_t^2 = 1 / tau (the file's information reduced to SE-Sync's
isotropic model: :meth:`SESyncModel.graph`) has error 0.5 (theta^2 / sigma_rot^2 +
||V(omega)^-1 u||^2 / sigma_t^2), with theta = |omega| the rotation residual angle and u the
chordal translation residual in the measurement's frame, whereas SE-Sync's terms are
kappa ||R_j - R_i R~_ij||^2 = 4 kappa (1 - cos theta) = (theta^2 - theta^4 / 12 + ...) /
sigma_rot^2 and tau ||u||^2 = ||u||^2 / sigma_t^2. So F = 2 x GTSAM's error up to a relative
O(theta^2) per edge (exact on noiseless edges); the optima differ by as much, which is why
:meth:`SESyncModel.objective` evaluates F itself at GTSAM's solution.

**Certificate.** With t_ref fixed (F is invariant to a shift of all t), F(R) = min_t F(R, t) =
tr(Y^T Q Y) with Y = [R_1^T; ...; R_n^T] and Q = M_YY - M_YT M_TT^-1 M_TY the Schur
complement of SE-Sync's sparse data matrix M (rows: translations T, then rotations Y). At
any rotations, Lambda_i = sym((Q Y)_i R_i) and C = Q - BlockDiag(Lambda) give SE-Sync's
certificate: F* >= F_SDP >= tr(Lambda) + d n min(0, lambda_min(C)), with tr(Lambda) = F(R).
Q is dense, so C is never formed: K_sigma = M - diag(0, Lambda + sigma I) is sparse, its
LDL^T inertia counts the eigenvalues of C below sigma (M_TT is positive definite), and
(C - sigma I)^-1 x is the Y part of K_sigma^-1 [0; x], which drives shift-invert Lanczos.
lambda_min is therefore an eigensolver's estimate, as in SE-Sync itself, not a proven bound
like the rotation certificate's (the rounding error of the factorization is not carried
through the Schur complement).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import _core
from .certificate import shift_invert_eigs
from .io import read_pose_graph
from .problem import Problem

#: Factor by which the trial shift grows until K_sigma has no negative pivot.
_SHIFT_GROWTH = 8.0


@dataclass(frozen=True)
class SESyncCertificate:
    """SE-Sync's certificate at given rotations.

    Attributes
    ----------
    cost : F(R) = min_t F(R, t) (= tr(Lambda)).
    lambda_min : Lanczos estimate of lambda_min(C) (the inertia shift sigma < lambda_min(C)
        when Lanczos returns no Ritz value).
    converged : whether Lanczos reported convergence.
    lower_bound : F(R) + d n min(0, lambda_min), a lower bound on the SE(d) optimum F*.
    """

    cost: float
    lambda_min: float
    converged: bool
    lower_bound: float


@dataclass(frozen=True, eq=False)
class SESyncModel:
    """SE-Sync's isotropic model of a 3D pose graph, indexed like ``keys`` (sorted file ids).

    edges (m, 2) 0-based, rotations (m, 3, 3) R~_ij, translations (m, 3) t~_ij, kappa and
    tau (m,) as in the module docstring.
    """

    keys: np.ndarray
    edges: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    kappa: np.ndarray
    tau: np.ndarray

    @classmethod
    def from_g2o(cls, path) -> "SESyncModel":
        """Every edge of a 3D g2o file (duplicates kept, as SE-Sync reads them)."""
        data = read_pose_graph(path)
        if data.d != 3:
            raise ValueError(f"{path}: SE-Sync's 3D model needs a 3D graph, got d = {data.d}")
        covariance = np.linalg.inv
        kappa = 3 / (2 * np.trace(covariance(data.information[:, :3, :3]), axis1=1, axis2=2))
        tau = 3 / np.trace(covariance(data.information[:, 3:, 3:]), axis1=1, axis2=2)
        keys = np.unique(data.edges)
        return cls(keys, np.searchsorted(keys, data.edges), data.rotations, data.translations,
                   kappa, tau)

    @property
    def n(self) -> int:
        return len(self.keys)

    def graph(self) -> gtsam.NonlinearFactorGraph:
        """``BetweenFactorPose3``s with sigma_rot^2 = 1/(2 kappa), sigma_t^2 = 1/tau: twice
        their error is F up to O(theta^2) per edge (module docstring)."""
        graph = gtsam.NonlinearFactorGraph()
        sigmas = np.sqrt(np.repeat(np.column_stack([1 / (2 * self.kappa), 1 / self.tau]), 3,
                                   axis=1))
        for (i, j), R, t, s in zip(self.edges, self.rotations, self.translations, sigmas):
            graph.add(gtsam.BetweenFactorPose3(int(self.keys[i]), int(self.keys[j]),
                                               gtsam.Pose3(gtsam.Rot3(R), t),
                                               gtsam.noiseModel.Diagonal.Sigmas(s)))
        return graph

    def poses(self, values: gtsam.Values):
        """(R (n, 3, 3), t (n, 3)) of Pose3 values under the keys."""
        poses = [values.atPose3(int(k)) for k in self.keys]
        return (np.array([p.rotation().matrix() for p in poses]),
                np.array([p.translation() for p in poses]))

    def objective(self, values: gtsam.Values) -> float:
        """F(R, t) of Pose3 values (module docstring)."""
        return self._cost(*self.poses(values))

    def _residuals(self, R: np.ndarray, t: np.ndarray):
        """(sqrt(kappa) (R_j - R_i R~_ij) (m, 3, 3), sqrt(tau) (t_j - t_i - R_i t~_ij) (m, 3))."""
        i, j = self.edges.T
        rotation = R[j] - R[i] @ self.rotations
        translation = t[j] - t[i] - np.einsum("mab,mb->ma", R[i], self.translations)
        return (np.sqrt(self.kappa)[:, None, None] * rotation,
                np.sqrt(self.tau)[:, None] * translation)

    def _cost(self, R: np.ndarray, t: np.ndarray) -> float:
        rotation, translation = self._residuals(R, t)
        return float((rotation ** 2).sum() + (translation ** 2).sum())

    def refine(self, values: gtsam.Values, *, max_iterations: int = 50,
               relative_tol: float = 1e-13) -> gtsam.Values:
        """Minimize F itself from Pose3 ``values``: Levenberg-Marquardt on the 12 residuals
        per edge of the module docstring, R_k <- R_k Exp(omega_k), t_k <- t_k + dt_k, with
        the pose of index 0 held fixed. Returns Pose3 values under the keys."""
        from scipy.spatial.transform import Rotation
        R, t = self.poses(values)
        cost, lam = self._cost(R, t), 1e-8
        for _ in range(max_iterations):
            J, r = self._jacobian(R, t)
            J = J[:, 6:]   # index 0 fixed
            H, g = (J.T @ J).tocsc(), J.T @ r
            while lam < 1e8:
                damped = _core.SparseLDLT((H + lam * sp.diags(H.diagonal())).tocsc())
                step = -damped.solve(g.reshape(-1, 1)).ravel()
                step = np.concatenate([np.zeros(6), step]).reshape(-1, 6)
                R_trial = R @ Rotation.from_rotvec(step[:, :3]).as_matrix()
                t_trial = t + step[:, 3:]
                trial = self._cost(R_trial, t_trial)
                if trial < cost:
                    break
                lam *= 10
            else:
                break
            decrease, lam = cost - trial, lam / 10
            R, t, cost = R_trial, t_trial, trial
            if decrease <= relative_tol * cost:
                break
        out = gtsam.Values()
        for key, Rk, tk in zip(self.keys, R, t):
            out.insert(int(key), gtsam.Pose3(gtsam.Rot3(Rk), tk))
        return out

    def _jacobian(self, R: np.ndarray, t: np.ndarray):
        """(J (12 m, 6 n) sparse, r (12 m,)) of the residuals, columns [omega_k, dt_k] per
        index: d(R_k Exp(omega))/d omega_a = R_k G_a with G_a = [e_a]_x."""
        m, n = len(self.edges), self.n
        i, j = self.edges.T
        G = np.array([[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
                      [[0, -1, 0], [1, 0, 0], [0, 0, 0]]], dtype=float)
        k, s = np.sqrt(self.kappa)[:, None, None, None], np.sqrt(self.tau)[:, None, None]
        RiG = np.einsum("mab,cbd->mcad", R[i], G)                    # (m, 3 gens, 3, 3)
        blocks = [  # (rows offset, values (m, rows, 3), column node, column offset)
            (0, (k * np.einsum("mab,cbd->mcad", R[j], G)).reshape(m, 3, 9).swapaxes(1, 2), j, 0),
            (0, -(k * RiG @ self.rotations[:, None]).reshape(m, 3, 9).swapaxes(1, 2), i, 0),
            (9, -(s * np.einsum("mcab,mb->mac", RiG, self.translations)), i, 0),
            (9, -s * np.eye(3), i, 3),
            (9, s * np.eye(3) + np.zeros((m, 3, 3)), j, 3)]
        rows, cols, data = [], [], []
        for row0, value, node, col0 in blocks:
            value = np.broadcast_to(value, (m,) + value.shape[1:])
            r_, c_ = value.shape[1:]
            rows.append(np.broadcast_to((12 * np.arange(m) + row0)[:, None, None]
                                        + np.arange(r_)[None, :, None], value.shape).ravel())
            cols.append(np.broadcast_to((6 * node + col0)[:, None, None]
                                        + np.arange(c_)[None, None, :], value.shape).ravel())
            data.append(value.ravel())
        J = sp.csc_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(12 * m, 6 * n))
        rotation, translation = self._residuals(R, t)
        return J, np.concatenate([rotation.reshape(m, 9), translation], axis=1).ravel()

    def data_matrix(self) -> sp.csc_matrix:
        """M ((n - 1 + 3n) square) with F = tr(Z^T M Z), Z = [T; Y] and t of index 0 removed.

        Edge e adds tau w w^T, w = e_j - e_i on T and -t~_ij^T on Y_i (so that
        w^T Z = t_j^T - t_i^T - t~_ij^T R_i^T), and kappa times the connection Laplacian on Y.
        """
        n, m = self.n, len(self.edges)
        i, j = self.edges.T
        rows = np.arange(m)
        W = sp.coo_matrix((np.concatenate([-np.ones(m), np.ones(m), -self.translations.ravel()]),
                           (np.concatenate([rows, rows, np.repeat(rows, 3)]),
                            np.concatenate([i, j, (n + 3 * i[:, None] + np.arange(3)).ravel()]))),
                          shape=(m, 4 * n)).tocsr()
        W = sp.diags(np.sqrt(self.tau)) @ W
        L = Problem.from_arrays(self.edges, self.rotations, self.kappa,
                                keys=np.arange(n)).laplacian()
        M = (W.T @ W + sp.block_diag([sp.csr_matrix((n, n)), L])).tocsc()
        keep = np.arange(1, 4 * n)
        return M[keep][:, keep].tocsc()

    def certificate(self, values: gtsam.Values, *, seed: int = 0) -> SESyncCertificate:
        """SE-Sync's certificate at the rotations of Pose3 ``values`` (module docstring)."""
        n, d = self.n, 3
        M = self.data_matrix()
        k = n - 1   # translations kept
        M_TT, M_TY, M_YY = M[:k, :k].tocsc(), M[:k, k:].tocsc(), M[k:, k:].tocsc()
        lu = spla.splu(M_TT)
        R, _ = self.poses(values)
        Y = np.swapaxes(R, 1, 2).reshape(d * n, d)
        QY = M_YY @ Y - M_TY.T @ lu.solve(np.asarray(M_TY @ Y))
        blocks = QY.reshape(n, d, d) @ R
        Lambda = sp.block_diag(list(0.5 * (blocks + np.swapaxes(blocks, 1, 2)))).tocsc()
        cost = float(np.einsum("ab,ab->", Y, QY))
        scale = float(M_YY.diagonal().mean())
        sigma, factor = -1e-12 * scale, None
        while factor is None:   # terminates: K_sigma is positive definite for sigma << 0
            sigma *= _SHIFT_GROWTH
            shifted = (M - sp.block_diag([sp.csc_matrix((k, k)),
                                          Lambda + sigma * sp.identity(d * n)])).tocsc()
            factor = _core.SparseLDLT(shifted)
            if not factor.ok or factor.negative_pivots > 0:
                factor = None
        C = spla.LinearOperator((d * n,) * 2, dtype=float, matvec=lambda x: (
            M_YY @ x - M_TY.T @ lu.solve(M_TY @ x) - Lambda @ x))
        eigenvalues, _, converged = shift_invert_eigs(C, _SchurSolve(factor, k), sigma, 1,
                                                      seed=seed)
        lam = float(eigenvalues[0]) if len(eigenvalues) else sigma
        return SESyncCertificate(cost, lam, converged, cost + d * n * min(0.0, lam))


class _SchurSolve:
    """x -> (C - sigma I)^-1 x as the Y part of K_sigma^-1 [0; x]."""

    def __init__(self, factor, k: int):
        self.factor, self.k = factor, k

    def solve(self, x: np.ndarray) -> np.ndarray:
        padded = np.vstack([np.zeros((self.k, x.shape[1])), x])
        return self.factor.solve(padded)[self.k:]
