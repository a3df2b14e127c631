"""The Riemannian staircase (Shonan Algorithm 2) by hand, level by level: Levenberg-Marquardt
at level p, the certificate (lambda_min and the proven lower bound), and the escape to p + 1
from a saddle.

    python examples/staircase_by_hand.py [--seed 5]

A random graph (30 rotations, 45 measurements, noise 0.3 rad) from a Haar-random start at
p = 3: with the default seed, LM stops at a saddle far above the optimum; the certificate
shows negative curvature, the escape step (Shonan eq. 27-28) descends along its eigenvector
at p = 4, and LM there reaches the certified global optimum. ``sg.solve`` does the same
steps (plus a cheaper first LM tolerance).
"""

import argparse

import numpy as np

import shonan_gtsam as sg
from shonan_gtsam.initialization import random_init
from shonan_gtsam.staircase import (
    StaircaseOptions,
    certify,
    escape,
    optimize_at,
    round_solution,
    tolerance,
)
from shonan_gtsam.synthetic import random_graph


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=5, help="seed of the random start")
    args = parser.parse_args()
    problem, _ = random_graph(30, 45, 0.3, seed=0)
    n, d = problem.n, problem.d
    options = StaircaseOptions(p_min=3, p_max=6)
    Q = random_init(problem, options.p_min, np.random.default_rng(args.seed))
    while True:
        p = Q.shape[-1]
        # Line 3: LM on SO(p)^n to a critical point (tight tolerance: the certificate and
        # the escape direction of Theorem 5 are for critical points).
        Q, iterations = optimize_at(problem, Q, options, relative_tol=1e-13)
        S = Q[:, :, :d]  # S_i = Q_i P in St(d, p)
        R = round_solution(S)  # line 13, Algorithm 1
        cost = problem.cost(R)
        tol = tolerance(problem, cost, options.rtol, options.atol)
        certificate = certify(problem, S, slack=0.25 * tol)  # lines 4-5, eq. 21
        bound = certificate.lower_bound(d, n)
        print(
            f"p = {p}: LM {iterations} iterations, f(S) = {certificate.trace:.6f}, "
            f"lambda_min(C) = {certificate.lambda_min:.3e} (proven >= "
            f"{certificate.lambda_lower:.3e})"
        )
        print(
            f"  rounded f(R) = {cost:.6f}, proven lower bound on f* = {bound:.6f}, "
            f"gap {cost - bound:.3e} (tolerance {tol:.1e})"
        )
        if cost - bound <= tol:
            print(f"  certified: f(R) - f* <= {cost - bound:.3e}")
            break
        if p >= options.p_max:
            print("  p_max reached without a certificate")
            break
        # Lines 7-9: lift to p + 1 and step along the eigenvector of lambda_min.
        Q = escape(problem, Q, certificate)
        print(
            f"  escape to p = {p + 1}: f drops from {certificate.trace:.6f} to "
            f"{problem.cost(Q[:, :, :d]):.6f}"
        )
    print(f"sg.solve (spectral init, SL): {sg.solve(problem).brief_report()}")


if __name__ == "__main__":
    main()
