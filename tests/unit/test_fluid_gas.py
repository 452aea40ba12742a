"""The gas solver alone (issue 13, tests 5): a particle-free channel gives Poiseuille's profile;
the projection satisfies the discrete continuity equation in every cell, and the volume that
enters minus the volume that leaves equals the change of the integral of eps (eps-rate term
on), with a moving, drag-loaded gas fraction. Each with a twin that must fail."""

import functools

import numpy as np
import pytest

import grainflow as gf
from grainflow.fluid.boundaries import Boundaries, make_condition
from grainflow.fluid.gas import GasSolver
from grainflow.fluid.grid import FluidGrid
from grainflow.fluid.pressure import PressureSolver

H, RHO, MU, G = 0.016, 1.0, 0.01, 1.0


@functools.lru_cache(maxsize=1)
def channel_profile():
    """The steady channel profile (16 cells across, walls at y = 0, H, driven by a body
    force G along x), run for 8 decay times of the slowest mode, H^2 / (nu pi^2): (y, u)."""
    dom = gf.Domain((0, 0, 0), (0.004, H, 0.004), (True, False, True))
    grid = FluidGrid.over(dom, [1, 16, 1])
    gas = GasSolver(grid, Boundaries([], grid.periodic), RHO, MU, (G, 0, 0),
                    PressureSolver("direct"), dt_max=1.0)
    eps = np.ones((1, 16, 1))
    zero, zero3 = np.zeros_like(eps), np.zeros((1, 16, 1, 3))
    t, t_end = 0.0, 8.0 * H * H * RHO / (MU * np.pi ** 2)
    while t < t_end:
        dt = gas.stable_dt()
        gas.advance(dt, t, eps, zero, zero3)
        t += dt
    return grid.centres(1), gas.u[0, :, 0, 0].copy()


def poiseuille_error(mu_reference: float) -> float:
    """Largest error of :func:`channel_profile` against u = G rho y (H - y) /
    (2 mu_reference), relative to its peak (the twin re-evaluates the same run)."""
    y, u = channel_profile()
    exact = G * RHO * y * (H - y) / (2.0 * mu_reference)
    return float(np.max(np.abs(u - exact)) / exact.max())


def test_channel_flow_is_poiseuille_within_one_percent():
    # 1 %: the tolerance; the cell-centred scheme's wall ghost (u_g = -u_c) is
    # second order, measured 0.39 % on 16 cells
    assert poiseuille_error(MU) < 0.01


def test_twin_poiseuille_with_a_viscosity_two_percent_off_fails():
    assert poiseuille_error(1.02 * MU) > 0.01


def bubbling_channel(eps_rate: bool = True, steps: int = 40):
    """Inflow at y-, outlet at y+, walls in x, periodic in z; a blob of low gas fraction with
    a drag load rises through the grid. Returns the gas and the per-step budgets."""
    dom = gf.Domain((0, 0, 0), (0.02, 0.04, 0.004), (False, False, True))
    grid = FluidGrid.over(dom, [8, 16, 2])
    bc = Boundaries([{"face": "y-", "type": "inflow", "velocity": [0, 0.3, 0],
                      "ramp": [[0.0, 0.1], [0.01, 0.3]]},
                     {"face": "y+", "type": "outlet", "pressure": 0.0}], grid.periodic)
    gas = GasSolver(grid, bc, 1.2, 1.8e-5, (0, -9.81, 0), PressureSolver("amg", rtol=1e-12),
                    eps_rate=eps_rate)
    x = grid.centres(0)[:, None, None]
    y = grid.centres(1)[None, :, None]
    budgets = []
    t = 0.0
    volume = grid.cell_volume
    for k in range(steps):
        dt = min(gas.stable_dt(), 2e-4)
        centre = 0.01 + 0.5 * t
        eps = 1.0 - 0.4 * np.exp(-((x - 0.01) ** 2 + (y - centre) ** 2) / (2 * 0.004 ** 2))
        eps = np.broadcast_to(eps, gas.eps.shape).copy()
        s_p = 200.0 * (1.0 - eps)
        s_c = np.zeros(eps.shape + (3,))
        if k == 0:
            gas.initialize(eps, t)
        before = gas.eps.copy()
        info = gas.advance(dt, t, eps, s_p, s_c)
        inflow = bc.normal_flux(1, 0, t + dt) * grid.h[0] * grid.h[2] * grid.cells[0] * \
            grid.cells[2]
        change = float((gas.eps - before).sum()) * volume / dt
        budgets.append((info["continuity_residual"], change, inflow, info["outflow"]))
        t += dt
    return gas, budgets


def test_projection_satisfies_continuity_and_the_volume_budget():
    gas, budgets = bubbling_channel()
    for residual, change, inflow, outflow in budgets:
        # per-cell residual: the solve's tolerance (rtol 1e-12 on a right-hand side of order
        # U / h ~ 1e2 1/s) leaves at most ~1e-9 1/s
        assert residual < 1e-8
        # the net outflow is the domain's loss of gas volume: d/dt int eps = in - out
        assert abs(change - (-outflow)) <= 1e-10 * inflow
        assert abs(outflow) > 0            # the budget is not trivially zero


def test_twin_without_the_eps_rate_term_the_volume_budget_fails():
    # with the eps-rate term off (MFIX-Exa's choice) the face fluxes are solenoidal, so the
    # change of int eps is not what leaves the box
    gas, budgets = bubbling_channel(eps_rate=False)
    worst = max(abs(change + outflow) / inflow for _, change, inflow, outflow in budgets[1:])
    assert worst > 1e-6


def test_face_conditions_reject_bad_input():
    with pytest.raises(ValueError, match="face 'w-'"):
        make_condition({"face": "w-", "type": "inflow"})
    with pytest.raises(ValueError, match="type: 'vent'"):
        make_condition({"face": "y-", "type": "vent"})
    with pytest.raises(ValueError, match="no component into the domain"):
        make_condition({"face": "y+", "type": "inflow", "velocity": [0, 0.5, 0]})
    with pytest.raises(ValueError, match="last speed"):
        make_condition({"face": "y-", "type": "inflow", "velocity": [0, 0.5, 0],
                        "ramp": [[0, 0.1], [1, 0.4]]})
    with pytest.raises(ValueError, match="do not apply"):
        make_condition({"face": "y-", "type": "no-slip", "pressure": 1.0})
    with pytest.raises(ValueError, match="periodic"):
        Boundaries([{"face": "z-", "type": "free-slip"}], (False, False, True))
    with pytest.raises(ValueError, match="needs an outlet"):
        Boundaries([{"face": "y-", "type": "inflow", "velocity": [0, 1, 0]}],
                   (False, False, True))
    with pytest.raises(ValueError, match="listed twice"):
        Boundaries([{"face": "y-"}, {"face": "y-"}], (False, False, False))


def test_inflow_ramp_interpolates_the_speed():
    c = make_condition({"face": "y-", "type": "inflow", "velocity": [0, 0.6, 0],
                        "ramp": [[0.0, 0.3], [1.0, 0.6]]})
    np.testing.assert_allclose(c.superficial_velocity(0.5), [0, 0.45, 0], rtol=1e-15)
    np.testing.assert_allclose(c.superficial_velocity(3.0), [0, 0.6, 0], rtol=1e-15)
