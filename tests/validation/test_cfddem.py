"""CFD-DEM coupling (issue 13): terminal velocity with a bitwise restart (test 2), a fixed bed
against Ergun (test 3), and momentum conservation of the two-way coupling (test 6). Each
with a twin that perturbs the answer and must fail."""

import copy
import functools
import math
import os
import tempfile

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import grainflow as gf
from grainflow.fluid.coupling import FluidCoupling, drag_coefficients
from grainflow.io.checkpoint import restore_checkpoint, write_checkpoint
from grainflow.physics.drag import DRAG_LAWS, cd_re_sphere

RHO_G, MU_G = 1.2, 1.8e-5

# -- test 2: terminal velocity (MFIX-Exa's DEM06 set-up) ---------------------------------------
D_P, RHO_P, U_IN = 100e-6, 2000.0, 0.4
PUBLISHED_SLIP = 0.4574         # MFIX-Exa DEM06's terminal slip velocity [m/s]


def terminal_simulation() -> gf.Simulation:
    """0.01 x 0.1 x 0.01 m, 5 x 50 x 5 cells, periodic in x and z, gas entering at the bottom
    at 0.4 m/s, one 100 um sphere of 2000 kg/m^3 released at rest at mid-height."""
    mat = gf.Material("p", RHO_P)
    law = gf.LinearSpringDashpot(k_n=100.0, restitution=0.9, friction=0.3)
    dom = gf.Domain((0, 0, 0), (0.01, 0.1, 0.01), (True, False, True))
    walls = [gf.PlaneWall((0, 0, 0), (0, 1, 0)), gf.PlaneWall((0, 0.1, 0), (0, -1, 0))]
    fluid = FluidCoupling(cells=[5, 50, 5], density=RHO_G, viscosity=MU_G,
                          drag="schiller-naumann", initial_velocity=(0, U_IN, 0),
                          boundaries=[{"face": "y-", "type": "inflow", "velocity": [0, U_IN, 0]},
                                      {"face": "y+", "type": "outlet", "pressure": 0.0}])
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), gravity=(0, -9.81, 0), walls=walls,
                        threads=1, fluid=fluid, ordering=None, dt=1e-4, skin=1e-3)
    sim.add_particles(np.array([[0.005, 0.05, 0.005]]), np.array([0.5 * D_P]))
    return sim


def slip_of(sim) -> float:
    u = sim.fluid.interpolate_field(sim.state.x, sim.fluid.gas.u)[0, 1]
    return float(u - sim.state.v[0, 1])


@functools.lru_cache(maxsize=1)
def terminal_run():
    """Slip at 0.01 s intervals to 0.35 s, the state at 0.35 s, and the same from a restart
    written at 0.15 s (into a new Simulation, driven to the same landing times)."""
    sim = terminal_simulation()
    times, slips = [0.0], [slip_of(sim)]
    state_015 = None
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "c.h5")
        for k in range(1, 36):
            sim.advance_to(0.01 * k)
            times.append(sim.time)
            slips.append(slip_of(sim))
            if k == 15:
                write_checkpoint(path, sim)
        again = terminal_simulation()
        restore_checkpoint(path, again)
        for k in range(16, 36):                 # the same landings as the first run
            again.advance_to(0.01 * k)
        state_015 = again
    return np.array(times), np.array(slips), sim, state_015


def ode_slip(times, drag_scale: float = 1.0):
    """The slip of the two-body ODE m dv/dt = -(m - rho_g V) g + B(s) s, s = U - v, with the
    Schiller-Naumann B of the particle (gas at U, eps = 1)."""
    volume = math.pi * D_P ** 3 / 6
    m = RHO_P * volume

    def b_of(s):
        re = RHO_G * D_P * abs(s) / MU_G
        return drag_scale * 0.75 * cd_re_sphere(re) * MU_G / D_P ** 2 * volume

    def rhs(t, y):
        s = U_IN - y[0]
        return [-(m - RHO_G * volume) * 9.81 / m + b_of(s) * s / m]
    sol = solve_ivp(rhs, (0, times[-1]), [0.0], t_eval=times, rtol=1e-10, atol=1e-12)
    terminal = brentq(lambda s: b_of(s) * s - (m - RHO_G * volume) * 9.81, 1e-6, 5.0)
    return U_IN - sol.y[0], terminal


def test_terminal_slip_matches_the_ode_and_the_published_value():
    times, slips, sim, _ = terminal_run()
    ode, terminal = ode_slip(times)
    # terminal slip: 1 % of MFIX-Exa's 0.4574 m/s and of the ODE's steady state
    assert abs(slips[-1] - PUBLISHED_SLIP) < 0.01 * PUBLISHED_SLIP
    assert abs(slips[-1] - terminal) < 0.01 * terminal
    # slip(t) within 2 % of the ODE where it has grown past 10 % of its final value (before,
    # the gas's own start from rest near the particle dominates a relative error)
    grown = ode > 0.1 * terminal
    assert np.max(np.abs(slips[grown] - ode[grown]) / ode[grown]) < 0.02


def test_twin_terminal_slip_with_drag_three_percent_off_fails():
    times, slips, _, _ = terminal_run()
    _, terminal = ode_slip(times, drag_scale=1.03)
    assert abs(slips[-1] - terminal) > 0.01 * terminal


def test_restart_of_a_coupled_run_is_bitwise():
    _, _, sim, restarted = terminal_run()
    for name in ("x", "v", "omega", "fluid_coefficient", "fluid_force", "fluid_impulse"):
        np.testing.assert_array_equal(sim.state.arrays[name], restarted.state.arrays[name],
                                      err_msg=name)
    for key in ("u", "p", "eps", "flux_x", "flux_y", "flux_z"):
        np.testing.assert_array_equal(sim.fluid.state_dict()[key],
                                      restarted.fluid.state_dict()[key], err_msg=key)
    assert sim.time == restarted.time and sim.step_count == restarted.step_count


def test_twin_restart_with_a_perturbed_gas_is_not_bitwise():
    sim = terminal_simulation()
    sim.advance_to(0.02)
    other = terminal_simulation()
    other.load_state_dict(copy.deepcopy(sim.state_dict()))
    other.fluid.gas.u[2, 25, 2, 1] *= 1.0 + 1e-12
    sim.advance_to(0.04)
    other.advance_to(0.04)
    assert not np.array_equal(sim.state.v, other.state.v)


# -- test 3: fixed bed against Ergun -----------------------------------------------------------
def ergun_gradient(eps, d, u_superficial):
    """-dp/dy [Pa/m] of Ergun (1952): 150 mu phi^2 U / (eps^3 d^2) + 1.75 rho phi U^2 /
    (eps^3 d)."""
    phi = 1.0 - eps
    return (150.0 * MU_G * phi ** 2 * u_superficial / (eps ** 3 * d ** 2)
            + 1.75 * RHO_G * phi * u_superficial ** 2 / (eps ** 3 * d))


H_CELL, NY = 2e-3, 24
BED_ROWS = (6, 18)                          # the cell rows the bed fills


def lattice_bed(eps_target):
    """8 spheres per cell at the quarter points of rows 6-17 (a uniform trilinear
    deposition): positions and the diameter giving gas fraction ``eps_target``."""
    h = H_CELL
    d = h * (6.0 * (1.0 - eps_target) / (8.0 * math.pi)) ** (1.0 / 3.0)
    q = np.array([0.25, 0.75]) * h
    xs = [(i * h + a, j * h + b, k * h + c) for i in range(2) for k in range(2)
          for j in range(*BED_ROWS) for a in q for b in q for c in q]
    return np.array(xs), d


def frozen_bed_gradient(x, d, u_sup, drag="gidaspow", steps=60):
    """-dp/dy [Pa/m] inside a frozen bed of spheres of diameter ``d`` at ``x`` (rows 9-14
    of a 2 x 24 x 2 column of 2 mm cells, periodic in x and z), gas entering at the
    superficial velocity ``u_sup``; and the mean gas fraction of those rows."""
    h = H_CELL
    dom = gf.Domain((0, 0, 0), (2 * h, NY * h, 2 * h), (True, False, True))
    fluid = FluidCoupling(cells=[2, NY, 2], density=RHO_G, viscosity=MU_G, drag=drag,
                          pressure_solver="direct", dt_max=1e-3,
                          boundaries=[{"face": "y-", "type": "inflow",
                                       "velocity": [0, u_sup, 0]},
                                      {"face": "y+", "type": "outlet", "pressure": 0.0}])
    gf.Simulation(dom, [gf.Material("p", 2500.0)], gf.ContactModel(
        gf.LinearSpringDashpot(k_n=1e3, restitution=0.9, friction=0.3)),
        walls=[gf.PlaneWall((0, 0, 0), (0, 1, 0))], threads=1, fluid=fluid, ordering=None)
    radius = np.full(len(x), 0.5 * d)
    eps, clipped = fluid.gas_fraction(x, radius)
    assert clipped == 0
    v = np.zeros_like(x)
    b = np.zeros(len(x))
    eps_p = fluid.interpolate_field(x, eps, filtered=False)[:, 0]
    gas = fluid.gas
    t = 0.0
    for _ in range(steps):
        u_p = fluid.interpolate_field(x, gas.u)
        drag_coefficients(DRAG_LAWS[drag], eps_p, u_p, v, radius, RHO_G, MU_G, b)
        sources = fluid.deposit_field(x, np.column_stack([b, b[:, None] * v]))
        dt = gas.stable_dt()
        gas.advance(dt, t, eps, sources[..., 0], sources[..., 1:4])
        t += dt
    p = gas.p.mean(axis=(0, 2))
    lo, hi = 9, 14
    gradient = -(p[hi] - p[lo]) / ((hi - lo) * h)
    return gradient, float(eps[:, lo:hi + 1, :].mean())


def fixed_bed_gradient(eps_target, reynolds, drag="gidaspow"):
    """The frozen lattice bed of :func:`lattice_bed` with the gas at particle Reynolds
    number ``reynolds`` = rho U d / mu: (-dp/dy [Pa/m], eps, d [m], U [m/s])."""
    x, d = lattice_bed(eps_target)
    u_sup = reynolds * MU_G / (RHO_G * d)
    gradient, eps = frozen_bed_gradient(x, d, u_sup, drag)
    return gradient, eps, d, u_sup


@pytest.mark.parametrize("eps_target, reynolds", [(0.4, 1.0), (0.5, 10.0), (0.6, 100.0)])
def test_fixed_bed_pressure_gradient_is_ergun(eps_target, reynolds):
    gradient, eps, d, u_sup = fixed_bed_gradient(eps_target, reynolds)
    assert abs(eps - eps_target) < 1e-12
    reference = ergun_gradient(eps, d, u_sup)
    # 1 %: the tolerance (Gidaspow is Ergun below eps = 0.8 but for its atan
    # blend, which weighs Wen-Yu by 0.6 % at eps = 0.6)
    assert abs(gradient - reference) < 0.01 * reference


def test_twin_fixed_bed_with_wen_yu_is_not_ergun():
    gradient, eps, d, u_sup = fixed_bed_gradient(0.5, 10.0, drag="wen-yu")
    reference = ergun_gradient(eps, d, u_sup)
    assert abs(gradient - reference) > 0.01 * reference


def total_force_coefficient(law, eps, reynolds):
    """F = F_total / (3 pi mu d U) of one sphere in a fixed bed (U superficial): BVK's
    drag-only F (Beetstra et al. 2007) over eps, TGS's total-force F (Tenneti et al. 2011),
    both written out here from the papers' formulas (physics/drag.py's docstring)."""
    phi = 1.0 - eps
    if law == "bvk":
        f = (10.0 * phi / eps ** 2 + eps ** 2 * (1.0 + 1.5 * math.sqrt(phi))
             + 0.413 * reynolds / (24.0 * eps ** 2) * (1.0 / eps + 3.0 * eps * phi
                                                       + 8.4 * reynolds ** -0.343)
             / (1.0 + 10.0 ** (3.0 * phi) * reynolds ** (-(1.0 + 4.0 * phi) / 2.0)))
        return f / eps
    return ((1.0 + 0.15 * reynolds ** 0.687) / eps ** 3 + 5.81 * phi / eps ** 3
            + 0.48 * phi ** (1.0 / 3.0) / eps ** 4
            + phi ** 3 * reynolds * (0.95 + 0.61 * phi ** 3 / eps ** 2))


@pytest.mark.parametrize("law", ["bvk", "tgs"])
def test_fixed_bed_with_bvk_and_tgs_gives_n_times_their_total_force(law):
    # -dp/dy = n F_total, n = phi / V_p the number density (the gas's weight is off)
    gradient, eps, d, u_sup = fixed_bed_gradient(0.5, 10.0, drag=law)
    reynolds = RHO_G * d * u_sup / MU_G            # Re = eps rho d |u - v| / mu, |u - v| = U/eps
    n = (1.0 - eps) / (math.pi * d ** 3 / 6.0)
    expected = n * 3.0 * math.pi * MU_G * d * u_sup * total_force_coefficient(law, eps,
                                                                              reynolds)
    assert abs(gradient - expected) < 0.01 * expected
    # twin: the other law's total force is not within 1 %
    other = "tgs" if law == "bvk" else "bvk"
    wrong = n * 3.0 * math.pi * MU_G * d * u_sup * total_force_coefficient(other, eps,
                                                                           reynolds)
    assert abs(gradient - wrong) > 0.01 * wrong


@functools.lru_cache(maxsize=1)
def random_bed():
    """A frozen random packing (random sequential addition, solid fraction about 0.32) in
    the bed rows, gas at U = 0.2 m/s: (-dp/dy [Pa/m], mean eps of the measured rows, d, U)."""
    from grainflow.geometry.fill import random_fill
    d = 0.8e-3
    r = np.full(460, 0.5 * d)
    x = random_fill((0, BED_ROWS[0] * H_CELL, 0), (2 * H_CELL, BED_ROWS[1] * H_CELL,
                                                   2 * H_CELL), r, periodic=(True, False, True),
                    seed=5)
    u_sup = 0.2
    gradient, eps = frozen_bed_gradient(x, d, u_sup)
    return gradient, eps, d, u_sup


def test_random_packing_pressure_gradient_is_ergun_within_five_percent():
    gradient, eps, d, u_sup = random_bed()
    assert 0.6 < eps < 0.72
    reference = ergun_gradient(eps, d, u_sup)
    # 5 %: the tolerance for a random packing, whose cell-to-cell eps varies
    assert abs(gradient - reference) < 0.05 * reference


def test_twin_random_packing_against_ergun_at_a_gas_fraction_two_points_off_fails():
    gradient, eps, d, u_sup = random_bed()
    reference = ergun_gradient(eps + 0.02, d, u_sup)
    assert abs(gradient - reference) > 0.05 * reference


# -- test 6: momentum --------------------------------------------------------------------------
def periodic_suspension(seed=3, filter_width=0.0):
    """A periodic box without gravity: 300 spheres (phi about 0.03) with random velocities
    about a mean drift of 0.3 m/s along x, in a gas at rest; contacts, drag and pressure all
    exchange momentum."""
    mat = gf.Material("p", 1500.0)
    law = gf.LinearSpringDashpot(k_n=50.0, restitution=0.8, friction=0.3)
    dom = gf.Domain((0, 0, 0), (0.012, 0.012, 0.012), (True, True, True))
    fluid = FluidCoupling(cells=[4, 4, 4], density=RHO_G, viscosity=MU_G, drag="gidaspow",
                          pressure_solver="direct", dt_max=2e-4, filter_width=filter_width)
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), threads=1, fluid=fluid,
                        ordering=None)
    from grainflow.geometry.fill import random_fill
    r = np.full(300, 0.4e-3)
    x = random_fill((0, 0, 0), (0.012, 0.012, 0.012), r, periodic=(True, True, True), seed=seed)
    rng = np.random.default_rng(seed)
    sim.add_particles(x, r, velocities=rng.normal(0, 0.2, (300, 3)) + [0.3, 0.0, 0.0])
    return sim


def total_momentum(sim) -> np.ndarray:
    """Gas + particles - the pending gap (owed to the gas) [kg m/s]."""
    st = sim.state
    return sim.fluid.gas.momentum() + (st.mass[:, None] * st.v).sum(axis=0) - \
        sim.fluid.momentum_gap(sim)


@pytest.mark.parametrize("filter_width", [0.0, 2.4e-3])
def test_momentum_is_conserved_by_the_two_way_coupling(filter_width):
    """With and without the diffusion filter (2.4 mm: 0.8 of a cell), which being symmetric
    keeps deposition and interpolation adjoint."""
    sim = periodic_suspension(filter_width=filter_width)
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = total_momentum(sim)
    drift = []
    for _ in range(200):
        x_n, v_n = sim.state.x.copy(), sim.state.v.copy()
        sim.fluid.step(sim, math.inf)
        fl = sim.fluid
        # the force the gas felt equals minus the particles' frozen force at v^n, to 1e-12
        gas_force = fl.grid.cell_volume * (fl.s_c - fl.s_p[..., None] * fl.gas.u).sum(
            axis=(0, 1, 2))
        u_p = fl.interpolate_field(x_n, fl.gas.u)
        particle_drag = (sim.state.fluid_coefficient[:, None] * (u_p - v_n)).sum(axis=0)
        assert np.all(np.abs(gas_force + particle_drag) <= 1e-12 * np.abs(particle_drag).max())
        drift.append(np.abs(total_momentum(sim) - start).max())
    assert max(drift) <= 1e-10 * scale
    assert np.abs(sim.fluid.gas.momentum()).max() > 1e-3 * scale   # the gas was set moving


def test_twin_momentum_without_the_gap_correction_drifts():
    sim = periodic_suspension()
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = total_momentum(sim)
    for _ in range(50):
        sim.fluid.step(sim, math.inf)
        sim.state.fluid_impulse[:] = 0.0          # drop the gap: the gas never gets it back
    assert np.abs(total_momentum(sim) - start).max() > 1e-8 * scale


# -- test 1 (the coupling's part): TGS outside its fitted range ---------------------------------
def test_tgs_warns_once_outside_its_fitted_range():
    from grainflow.fluid.coupling import DragRangeWarning
    sim = periodic_suspension()
    sim.fluid.law = DRAG_LAWS["tgs"]                 # phi about 0.03, below TGS's 0.1
    with pytest.warns(DragRangeWarning, match="outside the law's fitted range"):
        sim.fluid.step(sim, math.inf)
    import warnings as _w
    with _w.catch_warnings():
        _w.simplefilter("error", DragRangeWarning)
        sim.fluid.step(sim, math.inf)                # once per run


def test_twin_tgs_inside_its_range_does_not_warn():
    from grainflow.fluid.coupling import DragRangeWarning
    import warnings as _w
    x, d = lattice_bed(0.7)                          # phi 0.3
    fluid = FluidCoupling(cells=[2, NY, 2], drag="tgs", pressure_solver="direct",
                          initial_velocity=(0, 0.3, 0),
                          boundaries=[{"face": "y-", "type": "inflow", "velocity": [0, 0.3, 0]},
                                      {"face": "y+", "type": "outlet"}])
    sim = gf.Simulation(gf.Domain((0, 0, 0), (2 * H_CELL, NY * H_CELL, 2 * H_CELL),
                                  (True, False, True)), [gf.Material("p", 2500.0)],
                        gf.ContactModel(gf.LinearSpringDashpot(k_n=1e3, restitution=0.9,
                                                               friction=0.3)),
                        walls=[gf.PlaneWall((0, 0, 0), (0, 1, 0))], threads=1, fluid=fluid,
                        ordering=None, dt=1e-5)
    sim.add_particles(x[x[:, 1] < 0.03], 0.5 * d)
    with _w.catch_warnings():
        _w.simplefilter("error", DragRangeWarning)
        fluid.step(sim, 1e-4)


# -- test 6: a dilute suspension against the two-phase ODE --------------------------------------
def dilute_suspension():
    """A periodic box without gravity, 24 mm across, 6^3 cells: 520 spheres of 0.8 mm (phi
    0.01) moving at 0.5 m/s along x through gas at rest; no contacts can occur (a rigid
    translation)."""
    mat = gf.Material("p", 1500.0)
    law = gf.LinearSpringDashpot(k_n=50.0, restitution=0.8, friction=0.3)
    side = 0.024
    dom = gf.Domain((0, 0, 0), (side, side, side), (True, True, True))
    fluid = FluidCoupling(cells=[6, 6, 6], density=RHO_G, viscosity=MU_G, drag="wen-yu",
                          pressure_solver="direct", dt_max=2e-4)
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), threads=1, fluid=fluid,
                        ordering=None)
    from grainflow.geometry.fill import random_fill
    r = np.full(520, 0.4e-3)
    x = random_fill((0, 0, 0), (side,) * 3, r, periodic=(True, True, True), seed=8)
    sim.add_particles(x, r, velocities=np.tile([0.5, 0.0, 0.0], (520, 1)))
    return sim


@functools.lru_cache(maxsize=1)
def dilute_run():
    sim = dilute_suspension()
    st = sim.state
    volume = sim.domain.length.prod()
    times, slips = [0.0], [0.5]
    for k in range(1, 31):
        sim.advance_to(0.002 * k)
        gas_mean = sim.fluid.gas.momentum()[0] / (RHO_G * float(sim.fluid.gas.eps.sum())
                                                  * sim.fluid.grid.cell_volume)
        times.append(sim.time)
        slips.append(float(st.v[:, 0].mean()) - gas_mean)
    eps = 1.0 - float(np.sum(4.0 / 3.0 * math.pi * st.radius ** 3)) / volume
    return np.array(times), np.array(slips), eps, float(st.mass[0]), st.n, volume


def two_phase_slip(times, eps, m, n, volume, drag_scale=1.0):
    """Slip s = v - u of the two-phase ODE: m dv/dt = -B(s) s, rho eps V du/dt = n B(s) s,
    B = Wen-Yu beta/phi at eps and Re = eps rho d s / mu times V_p."""
    d = 0.8e-3
    vp = math.pi * d ** 3 / 6.0

    def b_of(s):
        re = eps * RHO_G * d * abs(s) / MU_G
        return drag_scale * 0.75 * cd_re_sphere(re) * MU_G / d ** 2 * eps ** -2.65 * vp

    def rhs(t, y):
        s = y[0]
        return [-b_of(s) * s * (1.0 / m + n / (RHO_G * eps * volume))]
    return solve_ivp(rhs, (0, times[-1]), [0.5], t_eval=times, rtol=1e-10, atol=1e-12).y[0]


def test_dilute_suspension_slip_follows_the_two_phase_ode():
    times, slips, eps, m, n, volume = dilute_run()
    ode = two_phase_slip(times, eps, m, n, volume)
    # 1 % of the initial slip: the tolerance
    assert np.max(np.abs(slips - ode)) < 0.01 * 0.5
    assert slips[-1] < 0.6 * slips[0]                 # the slip has decayed substantially


def test_twin_dilute_suspension_against_a_drag_five_percent_off_fails():
    times, slips, eps, m, n, volume = dilute_run()
    ode = two_phase_slip(times, eps, m, n, volume, drag_scale=1.05)
    assert np.max(np.abs(slips - ode)) > 0.01 * 0.5


# -- the adaptive scheme with a gas -----------------------------------------------------------
def test_adaptive_scheme_conserves_momentum_and_follows_the_terminal_ode():
    """AdaptiveIntegrator(reuse_force=False): each accepted Heun step's fluid impulse,
    dt (C - B (v^n + v*) / 2), is booked on commit; momentum of the periodic suspension to
    1e-10 over 50 fluid steps, and the falling sphere's slip at 0.12 s within 1 % of the
    ODE's."""
    from grainflow.integrators.adaptive import AdaptiveIntegrator
    sim = periodic_suspension()
    sim.integrator = AdaptiveIntegrator(tol=1e-3, reuse_force=False)
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = total_momentum(sim)
    for _ in range(50):
        sim.fluid.step(sim, math.inf)
    assert np.abs(total_momentum(sim) - start).max() <= 1e-10 * scale
    assert sim.integrator.accepted > 50
    one = terminal_simulation()
    # dt_max the case's fixed step: the default cap t_c / 5 (contact time of this soft,
    # 100 um sphere) holds without contacts when a gas acts (83,520 steps, 34 s)
    one.integrator = AdaptiveIntegrator(tol=1e-3, reuse_force=False, dt_max=1e-4)
    one.advance_to(0.12)
    ode, _ = ode_slip(np.array([0.0, 0.12]))
    assert abs(slip_of(one) - ode[-1]) < 0.01 * ode[-1]


def test_twin_adaptive_impulse_booked_at_the_start_velocity_breaks_momentum(monkeypatch):
    """The same suspension with each accepted step booked as dt (C - B v^n) (the Euler
    impulse, not the trapezoid Heun applies): the momentum gap is no longer closed."""
    from grainflow.fluid.coupling import FluidCoupling
    from grainflow.integrators.adaptive import AdaptiveIntegrator

    def book_start_velocity(self, sim, result, released_kin):
        if self.booking:
            st = sim.state
            v0 = released_kin[1][:st.n]
            st.fluid_impulse[:] += result.dt * (st.fluid_force
                                                - st.fluid_coefficient[:, None] * v0)
    monkeypatch.setattr(FluidCoupling, "book_step", book_start_velocity)
    sim = periodic_suspension()
    sim.integrator = AdaptiveIntegrator(tol=1e-3, reuse_force=False)
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = total_momentum(sim)
    for _ in range(50):
        sim.fluid.step(sim, math.inf)
    assert np.abs(total_momentum(sim) - start).max() > 1e-10 * scale


# -- the multirate scheme with a gas ------------------------------------------------------------
def _multirate_suspension(substeps=10):
    from grainflow.integrators.multirate import MultirateIntegrator
    sim = periodic_suspension()
    sim.integrator = MultirateIntegrator(substeps=substeps)
    return sim


def test_multirate_scheme_conserves_momentum_and_follows_the_terminal_ode():
    """Multirate coarse steps inside the fluid steps: the active set sub-steps with the fluid
    term collecting, the inactive particles fly exactly under the frozen force and book
    m (v' - v) - m g dt_C, a redo restores the impulse field; momentum of the periodic
    suspension to 1e-10 over 50 fluid steps, and the lone falling sphere (inactive: its
    flights are exact) within 1 % of the terminal ODE at 0.12 s."""
    from grainflow.integrators.multirate import MultirateIntegrator
    sim = _multirate_suspension()
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = total_momentum(sim)
    for _ in range(50):
        sim.fluid.step(sim, math.inf)
    assert np.abs(total_momentum(sim) - start).max() <= 1e-10 * scale
    d = sim.integrator.diagnostics()
    assert d["coarse_steps"] > 20 and d["active_fraction"] < 0.5
    one = terminal_simulation()
    one.integrator = MultirateIntegrator(substeps=5)
    one.advance_to(0.12)
    assert one.integrator.diagnostics()["coarse_steps"] > 100
    ode, _ = ode_slip(np.array([0.0, 0.12]))
    assert abs(slip_of(one) - ode[-1]) < 0.01 * ode[-1]


def test_twin_multirate_flights_without_their_impulse_break_momentum(monkeypatch):
    """The same suspension with the flights' fluid impulse not collected (the collect flag
    off during the free-flight pass): the gas never gets it back."""
    from grainflow.backends.cpu.backend import CpuBackend
    flight = CpuBackend.ballistic_step

    def without_impulse(self, system, terms, dt, out, loads, idx=None):
        term = next(t for t in terms if t.name == "fluid")
        was = term.collect[0]
        term.collect[0] = 0.0
        try:
            return flight(self, system, terms, dt, out, loads, idx=idx)
        finally:
            term.collect[0] = was
    monkeypatch.setattr(CpuBackend, "ballistic_step", without_impulse)
    sim = _multirate_suspension()
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = total_momentum(sim)
    for _ in range(50):
        sim.fluid.step(sim, math.inf)
    assert sim.integrator.diagnostics()["coarse_steps"] > 20
    assert np.abs(total_momentum(sim) - start).max() > 1e-8 * scale


def test_euler_free_with_a_gas_is_refused():
    from grainflow.integrators.free_flight import EulerFreeIntegrator
    sim = periodic_suspension()
    sim.integrator = EulerFreeIntegrator()
    with pytest.raises(ValueError, match="euler-free"):
        sim.fluid.step(sim, math.inf)


def test_twin_adaptive_scheme_with_a_reused_start_force_is_refused():
    from grainflow.integrators.adaptive import AdaptiveIntegrator
    sim = periodic_suspension()
    sim.integrator = AdaptiveIntegrator(tol=1e-3)
    with pytest.raises(ValueError, match="reuse_force=False"):
        sim.fluid.step(sim, math.inf)


def test_a_fluid_step_within_the_landing_tolerance_is_not_taken():
    # Simulation.advance_to lands within 1e-12 max(1, |t|) of its target: a fluid step asked
    # for what is left then would be a sliver (its gas-fraction rate divided by ~1e-11 s)
    sim = periodic_suspension()
    sim.fluid.step(sim, math.inf)
    t, steps = sim.time, sim.fluid.steps
    assert sim.fluid.step(sim, t + 0.9e-12) == 0.0
    assert sim.fluid.steps == steps and sim.time == t
    # twin: a remainder above the tolerance is stepped, to the remainder
    assert sim.fluid.step(sim, t + 5e-12) == pytest.approx(5e-12, rel=1e-3)
    assert sim.fluid.steps == steps + 1
