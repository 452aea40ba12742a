"""The backend seam, the force terms and the integrators, run against every backend
(``backend_name``: tests/conftest.py). Absolute errors against closed forms; each group has a
twin that perturbs the answer and must fail."""

import math

import numpy as np
import pytest
from numba import njit, prange

import grainflow as gf
from grainflow.forces import AnalyticWallsTerm, FluidForceTerm, GravityTerm, MeshWallsTerm
from grainflow.forces.registry import TERM_SLOTS, particle_record
from grainflow.integrators.adaptive import AdaptiveIntegrator
from grainflow.integrators.euler import EulerIntegrator
from grainflow.kernels.records import FORCE, POS

G = np.array([0.3, -0.2, -9.81])
R = 1e-3
K_N = 1.0e3


def free_particle(backend_name, v0=(0.1, 0.2, 0.3), integrator=None, walls=()):
    p = gf.LinearSpringDashpot(k_n=K_N, restitution=0.9, friction=0.3)
    sim = gf.Simulation(gf.Domain((-1, -1, -1), (1, 1, 1)), [gf.Material("m", 2500.0)],
                        gf.ContactModel(p, p), gravity=G, walls=walls, threads=1,
                        backend=backend_name, integrator=integrator)
    sim.add_particles([[0.0, 0.0, 0.5]], R, velocities=[v0])
    return sim


# -- the pair body's compile-time variant ---------------------------------------------------------
@pytest.mark.parametrize("law, linear", [
    (gf.LinearSpringDashpot(k_n=K_N, restitution=0.9, friction=0.3), True),
    (gf.LinearSpringDashpot(k_n=K_N, restitution=0.9, friction=0.3, rolling_friction=0.05),
     False),
    (gf.HertzMindlin(restitution=0.9, friction=0.3), False)])
def test_pair_variant_is_linear_sliding_only_for_the_plain_linear_law(backend_name, law, linear):
    from grainflow.kernels.records import LINEAR_SLIDING, VARIANT
    sim = gf.Simulation(gf.Domain((-1, -1, -1), (1, 1, 1)),
                        [gf.Material("m", 2500.0, youngs_modulus=1e7, poisson_ratio=0.3)],
                        gf.ContactModel(law, law), threads=1, backend=backend_name)
    sim.add_particles([[0.0, 0.0, 0.0], [1.9 * R, 0.0, 0.0]], R)
    variant = sim.backend.pairs(sim.system)[VARIANT]
    assert (variant.ndim == LINEAR_SLIDING.ndim) is linear


# -- records ------------------------------------------------------------------------------------
FIRST, SECOND = 0, 1


@njit(parallel=True)
def _write_through(n, record):
    for c in prange(2):
        for i in range(c, n, 2):
            record[FIRST][i] = 1.0 + record[SECOND][i]


def test_plain_tuple_records_write_through_in_prange():
    """The record layout the kernels rely on: writes through a plain tuple's arrays inside a
    parallel loop reach the caller's arrays."""
    a, b = np.zeros(5), np.arange(5.0)
    _write_through(5, (a, b))
    assert np.array_equal(a, 1.0 + b)
    assert not np.array_equal(np.zeros(5), 1.0 + b)       # twin: the untouched array


# -- force terms ----------------------------------------------------------------------------------
def test_every_particle_stage_term_is_registered():
    assert set(TERM_SLOTS) == {"gravity", "walls", "fluid"}
    assert TERM_SLOTS["gravity"] is GravityTerm and TERM_SLOTS["walls"] is AnalyticWallsTerm
    assert TERM_SLOTS["fluid"] is FluidForceTerm
    assert MeshWallsTerm.stage == "pair"


def test_fluid_term_gives_c_minus_b_v_and_collects_its_impulse(backend_name):
    """F = C - B v (forces.fluid) at the evaluated velocity, on top of gravity; with the
    collect flag set, an evaluation of a step dt adds F dt to the impulse; dt = 0 adds
    nothing."""
    from grainflow.fluid.coupling import FluidCoupling
    p = gf.LinearSpringDashpot(k_n=K_N, restitution=0.9, friction=0.3)
    sim = gf.Simulation(gf.Domain((-1, -1, -1), (1, 1, 1), (True, True, True)),
                        [gf.Material("m", 2500.0)], gf.ContactModel(p, p), gravity=G,
                        threads=1, backend=backend_name,
                        fluid=FluidCoupling(cells=[2, 2, 2], pressure_solver="direct"))
    v0 = np.array([0.1, 0.2, 0.3])
    sim.add_particles([[0.0, 0.0, 0.5]], R, velocities=[v0])
    st = sim.state
    b, c = 2.5e-6, np.array([1e-6, -2e-6, 3e-6])
    st.fluid_coefficient[0] = b
    st.fluid_force[0] = c
    expected = st.mass[0] * G + c - b * v0
    sim.compute_forces()
    assert np.abs(st.force[0] - expected).max() <= 1e-15 * np.abs(expected).max() * 4
    assert np.abs(st.force[0] - (st.mass[0] * G + c)).max() > 1e-3 * b * 0.1   # twin: no B v
    assert np.array_equal(st.fluid_impulse[0], np.zeros(3))
    term = next(t for t in sim.terms if t.name == "fluid")
    term.collect[0] = 1.0
    sim.compute_forces(dt=1e-4)
    np.testing.assert_allclose(st.fluid_impulse[0], 1e-4 * (c - b * v0), rtol=1e-15,
                               atol=0)
    term.collect[0] = 0.0
    sim.compute_forces(dt=1e-4)
    np.testing.assert_allclose(st.fluid_impulse[0], 1e-4 * (c - b * v0), rtol=1e-15,
                               atol=0)


def test_gravity_term_gives_m_g(backend_name):
    sim = free_particle(backend_name)
    sim.compute_forces()
    m = sim.state.mass[0]
    assert np.abs(sim.state.force[0] - m * G).max() <= 1e-15 * m * 10
    assert np.abs(sim.state.force[0] - m * G * 1.001).max() > 1e-15 * m * 10    # twin


def test_an_absent_term_contributes_nothing(backend_name):
    sim = free_particle(backend_name)
    record = particle_record([AnalyticWallsTerm()], sim.system)      # no gravity term
    assert np.array_equal(record[0], np.zeros(3))
    with pytest.raises(ValueError, match="not registered"):
        bogus = type("Bogus", (), {"name": "bogus", "stage": "particle"})()
        particle_record([bogus], sim.system)


def test_wall_term_is_the_lsd_force_at_rest(backend_name):
    """A sphere at rest, overlapping a plane by delta: F = k_n delta along the normal (the
    dashpot and the spring are zero at zero velocity), plus m g."""
    delta = 1e-5
    sim = free_particle(backend_name, v0=(0, 0, 0),
                        walls=[gf.PlaneWall((0, 0, 0.5 - R + delta), (0, 0, 1.0))])
    sim.compute_forces()
    m = sim.state.mass[0]
    want = m * G + np.array([0.0, 0.0, K_N * delta])
    tol = 1e-9 * K_N * delta               # round-off of R - gap at |x| ~ 0.5 m
    assert np.abs(sim.state.force[0] - want).max() <= tol
    twin = m * G + np.array([0.0, 0.0, K_N * delta * 1.001])
    assert np.abs(sim.state.force[0] - twin).max() > tol


def _touching_and_free(backend_name, integrator=None, delta=1e-5):
    """Sphere 0 at rest overlapping a floor by delta, sphere 1 at rest far above it (its
    reach mask clear), both under gravity."""
    p = gf.LinearSpringDashpot(k_n=K_N, restitution=0.9, friction=0.3)
    floor = gf.PlaneWall((0, 0, -0.5 - R + delta), (0, 0, 1.0))
    sim = gf.Simulation(gf.Domain((-1, -1, -1), (1, 1, 1)), [gf.Material("m", 2500.0)],
                        gf.ContactModel(p, p), gravity=G, walls=[floor], threads=2,
                        backend=backend_name, integrator=integrator)
    sim.add_particles([[0.0, 0.0, -0.5], [0.0, 0.0, 0.5]], R, velocities=[(0, 0, 0)] * 2)
    return sim


@pytest.mark.parametrize("scheme", ["euler", "heun"])
def test_wall_loads_reach_only_their_particle_in_every_fused_pass(backend_name, scheme):
    """The walls run in their own stage of each fused particle pass and hand their loads to
    the particle loop: the Euler pass's loads, and the Heun corrector's (kept as the next
    start force), are m g + k_n delta on the sphere in contact and m g on the other. Twin:
    the free sphere's loads with the wall's added (what a stage writing the wrong row, or a
    loop not reading back, would give) are far off."""
    delta = 1e-5
    integ = AdaptiveIntegrator(tol=1e-3) if scheme == "heun" else None
    sim = _touching_and_free(backend_name, integ, delta)
    m = sim.state.mass
    wall = np.array([0.0, 0.0, K_N * delta])
    # first step: no list yet, every reach mask set (both spheres go through the stage);
    # second step: sphere 1's mask is clear (the particle loop adds nothing for it). Euler's
    # first loads are at the start state (exact up to round-off); later ones, and Heun's at
    # the corrector's state, see the sphere pushed up by the wall: k delta / m ~ 950 m/s^2
    # over dt ~ 6e-6 s moves it by ~0.4 % of delta, and its dashpot adds as much (Heun's
    # steps are longer: 2 % seen; the bound is 5 %, a hand-over test, not an accuracy one)
    steps = ((1, 1e-9), (2, 1e-2)) if scheme == "euler" else ((1, 5e-2), (2, 5e-2))
    for _, tol in steps:
        sim.step()
        tol *= K_N * delta
        assert np.abs(sim.state.force[0] - (m[0] * G + wall)).max() <= tol
        assert np.array_equal(sim.state.force[1], m[1] * G)
        assert np.abs(sim.state.force[1] - (m[1] * G + wall)).max() > 10 * tol    # twin
        reach = sim.backend.terms_record(sim.system, sim.terms)[2]
        assert reach[1] == 0 and reach[0] != 0


# -- integrators ----------------------------------------------------------------------------------
def test_euler_step_is_the_symplectic_update_bitwise(backend_name):
    sim = free_particle(backend_name)
    x0, v0 = sim.state.x[0].copy(), sim.state.v[0].copy()
    dt = 1e-4
    sim.step(dt)
    v1 = v0 + G * dt                     # F / m = g exactly (m g / m)
    m = sim.state.mass[0]
    v1 = v0 + (m * G) * (1.0 / m) * dt
    assert np.array_equal(sim.state.v[0], v1)
    assert np.array_equal(sim.state.x[0], x0 + v1 * dt)
    assert not np.array_equal(sim.state.x[0], x0 + v0 * dt)        # twin: explicit Euler


def test_heun_step_is_exact_in_free_flight(backend_name):
    """Under constant gravity the trapezoidal corrector is exact: x = x0 + v0 t + g t^2 / 2."""
    sim = free_particle(backend_name, integrator=AdaptiveIntegrator(tol=1e-3))
    x0, v0 = sim.state.x[0].copy(), sim.state.v[0].copy()
    sim.run(steps=5)
    t = sim.time
    want = x0 + v0 * t + 0.5 * G * t * t
    assert np.abs(sim.state.x[0] - want).max() <= 1e-15 * 10
    assert np.abs(sim.state.x[0] - (x0 + v0 * t)).max() > 1e-6 * t * t    # twin: no gravity


def test_integrators_never_commit(backend_name):
    """advance() leaves the system as it was; only the Simulation's commit changes it."""
    for integ in (EulerIntegrator(), AdaptiveIntegrator(tol=1e-3)):
        sim = free_particle(backend_name, integrator=integ)
        sim.run(steps=2)
        sim._prepare_step()
        before = {k: a.copy() for k, a in sim.state.arrays.items()}
        version = sim.system.version
        result = integ.advance(sim.system, sim.backend, sim.terms)
        assert sim.system.version == version
        assert all(np.array_equal(before[k], sim.state.arrays[k]) for k in before)
        assert not np.array_equal(result.kinematics[POS], before["x"])    # twin


def test_advance_to_lands_exactly(backend_name):
    for integ in (EulerIntegrator(), AdaptiveIntegrator(tol=1e-3)):
        sim = free_particle(backend_name, integrator=integ)
        t_end = 12.34567 * sim.dt
        assert sim.advance_to(t_end)
        assert sim.time == t_end
        assert sim.step_count >= 1


def test_backend_loads_record_is_the_state(backend_name):
    sim = free_particle(backend_name)
    loads = sim.backend.loads(sim.system)
    assert loads[FORCE] is sim.state.force
    assert math.isfinite(float(sim.backend.nbytes()))
