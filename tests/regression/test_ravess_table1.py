"""The unit-weight, rotation-only SE-Sync graphs (first measurement per pair, kappa = 1) are
certified at the optima measured with SE-Sync and RAveSS (../shared/datasets/README.md), in
the RAveSS paper's convention f* = -(3n + 2 sum tr(R_ij R_j R_i^T))."""
import pytest

import shonan_gtsam as sg
from shonan_gtsam import datasets

OPTIMA = {
    "smallGrid3D": -2118.2019,
    "parking-garage": -42632.9974,
    "sphere2500": -37185.1343,
    "sphere_bignoise_vertex3": -56981.6918,
    "torus3D": -69227.0581,
    "cubicle": -92163.0796,
}


def local(name):
    try:
        return datasets.load(name, download=False, fallback=False)
    except FileNotFoundError as missing:
        pytest.skip(str(missing))


@pytest.mark.parametrize("name", OPTIMA)
def test_sesync_graph_certified_at_known_optimum(name):
    problem = sg.Problem.from_g2o(local(name), weights="unit", duplicates="first")
    result = sg.solve(problem)
    assert result.certified
    assert problem.ravess_value(result.cost) == pytest.approx(OPTIMA[name], abs=1e-4)
    # the proven bound, converted, brackets the known optimum
    assert problem.ravess_value(result.lower_bound) <= OPTIMA[name] + 1e-4
