"""C-RAveSS (RAveSS Thm 4) on edge orders and topologies; its optimality on the Table 2 rows
is checked in tests/regression/test_ravess_table2.py."""

import numpy as np
import pytest

import shonan_gtsam as sg
from shonan_gtsam import so, synthetic
from shonan_gtsam.baselines.cycle import cycle_order, solve_cycle


def test_edges_stored_against_the_walk_and_shuffled():
    problem, _ = synthetic.cycle_graph(12, 0.3, seed=1)
    rng = np.random.default_rng(0)
    flip = rng.random(problem.m) < 0.5
    edges = problem.edges.copy()
    edges[flip] = edges[flip, ::-1]
    R = problem.rotations.copy()
    R[flip] = np.swapaxes(R[flip], 1, 2)
    order = rng.permutation(problem.m)
    shuffled = sg.Problem.from_arrays(edges[order] * 10, R[order])
    closed = solve_cycle(shuffled)
    assert closed.certified
    assert closed.cost == pytest.approx(sg.solve(problem).cost, rel=1e-9)
    nodes, steps, _ = cycle_order(shuffled)
    assert sorted(nodes.tolist()) == list(range(12)) and sorted(steps.tolist()) == list(range(12))


def test_rejects_other_topologies_and_unequal_weights():
    path, _ = synthetic.random_graph(10, 9, 0.1, seed=0)  # a tree
    with pytest.raises(ValueError, match="cycle graph"):
        sg.solve(path, method="C-RAveSS")
    dense, _ = synthetic.random_graph(10, 20, 0.1, seed=0)
    with pytest.raises(ValueError, match="cycle graph"):
        solve_cycle(dense)
    two, _ = synthetic.cycle_graph(10, 0.1, seed=0)
    both = sg.Problem.from_arrays(
        np.vstack([two.edges, two.edges + 10]), np.concatenate([two.rotations, two.rotations])
    )
    with pytest.raises(ValueError, match="single cycle|cycle graph"):
        solve_cycle(both)
    cycle, _ = synthetic.cycle_graph(10, 0.1, seed=0)
    weighted = sg.Problem.from_arrays(cycle.edges, cycle.rotations, np.arange(1.0, 11.0))
    with pytest.raises(ValueError, match="equal weights"):
        solve_cycle(weighted)
    planar = sg.Problem.from_arrays(
        cycle.edges, so.random_rotations(10, 2, np.random.default_rng(0))
    )
    with pytest.raises(ValueError, match="SO\\(3\\)"):
        solve_cycle(planar)
