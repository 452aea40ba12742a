"""The pressure Poisson solve (fluid/pressure.py): second-order convergence to closed-form
solutions with walls, a fixed-value face and periodic axes; the three solvers agree on a
variable coefficient; bad settings name their key. Each check has a twin."""

import math

import numpy as np
import pytest

from grainflow.fluid.pressure import VALUE, WALL, PressureSolver


def constant_sigma(shape):
    nx, ny, nz = shape
    return (np.ones((nx + 1, ny, nz)), np.ones((nx, ny + 1, nz)), np.ones((nx, ny, nz + 1)))


def error(n, fixed, kind="direct", amplitude=1.0):
    """Max error of phi on an n x 4 x 4 grid over [0, 1] x [0, 0.25]^2, periodic in y and z:
    fixed: phi = sin(pi x / 2) with phi(0) = 0 (a fixed-value face) and zero flux at x = 1;
    else phi = cos(pi x), zero flux at both ends (pinned; compared up to a constant)."""
    shape = (n, 4, 4)
    h = np.array([1.0 / n, 0.0625, 0.0625])
    x = (np.arange(n) + 0.5) / n
    if fixed:
        exact = np.sin(0.5 * math.pi * x)
        lap = -(0.5 * math.pi) ** 2 * exact
        faces = {(0, 0): (VALUE, 0.0), (0, 1): (WALL, 0.0)}
    else:
        exact = np.cos(math.pi * x)
        lap = -math.pi ** 2 * exact
        faces = {}
    b = np.broadcast_to(lap[:, None, None], shape).copy()
    phi = PressureSolver(kind).solve(constant_sigma(shape), b, h, (False, True, True), faces)
    got = phi[:, 1, 2]
    exact = amplitude * exact
    if not fixed:
        got = got - got.mean()
        exact = exact - exact.mean()
    return float(np.abs(got - exact).max())


@pytest.mark.parametrize("fixed", [True, False])
def test_second_order_convergence_to_closed_forms(fixed):
    coarse, fine = error(16, fixed), error(32, fixed)
    assert fine < 2e-3 and 3.5 < coarse / fine < 4.5
    # twin: against a closed form 1 % off in amplitude the error is over 5x larger
    assert error(32, fixed, amplitude=1.01) > 5 * fine


def test_the_three_solvers_agree_on_a_variable_coefficient():
    rng = np.random.default_rng(3)
    shape = (10, 8, 6)
    sigma = tuple(0.5 + rng.random(s) for s in ((11, 8, 6), (10, 9, 6), (10, 8, 7)))
    b = rng.normal(size=shape)
    h = np.array([0.01, 0.012, 0.02])
    faces = {(1, 1): (VALUE, 2.0)}                # an outlet at y = hi, walls elsewhere
    phis = {k: PressureSolver(k, rtol=1e-12).solve(sigma, b, h, (True, False, False), faces)
            for k in ("direct", "cg", "amg")}
    scale = np.abs(phis["direct"]).max()
    for k in ("cg", "amg"):
        assert np.abs(phis[k] - phis["direct"]).max() < 1e-8 * scale
    # twin: the same solve with the outlet at 2.1 differs by about 0.1 (a shifted level)
    other = PressureSolver("direct").solve(sigma, b, h, (True, False, False),
                                           {(1, 1): (VALUE, 2.1)})
    assert np.abs(other - phis["direct"]).max() > 0.05


def test_the_amg_hierarchy_is_reused_and_rebuilt():
    shape = (12, 12, 4)
    solver = PressureSolver("amg", rebuild_every=3)
    b = np.random.default_rng(4).normal(size=shape)
    for _ in range(7):
        solver.solve(constant_sigma(shape), b, np.full(3, 0.01), (False, False, True),
                     {(0, 1): (VALUE, 0.0)})
    assert solver.rebuilds == 3 and solver.iterations > 0     # solves 1, 4, 7


def test_bad_settings_name_their_key():
    with pytest.raises(ValueError, match="fluid.pressure_solver"):
        PressureSolver("multigrid")
    with pytest.raises(ValueError, match="fluid.solver_rtol"):
        PressureSolver("cg", rtol=0.0)
