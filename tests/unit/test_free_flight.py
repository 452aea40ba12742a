"""Contact-aware fixed stepping (scheme "euler-free", issue 14) and the predicted contact
onsets it rests on. Absolute errors against closed forms or against fixed Euler; each group has
a twin that perturbs the answer and must fail."""

import math

import h5py
import numpy as np
import pytest

import grainflow as gf
from grainflow.integrators.free_flight import EulerFreeIntegrator, skin_time
from grainflow.io.checkpoint import restore_checkpoint, write_checkpoint
from grainflow.kernels.onset_body import first_root, pair_onset, wall_onset
from grainflow.geometry.walls import PlaneWall

R = 1.0e-3                       # [m]
K_N = 1.0e4                      # [N/m]
G = (0.0, 0.0, -9.81)


# -- the onset bodies -----------------------------------------------------------------------------
@pytest.mark.parametrize("c0, c1, c2", [(1.0, -3.0, 2.0), (2.0, -1.0, -0.5), (1e-12, -1.0, 1e6),
                                        (4.0, -2.0, 0.0), (1.0, 0.5, -2.0)])
def test_first_root_is_the_smallest_positive_root(c0, c1, c2):
    roots = np.roots([c2, c1, c0]) if c2 != 0.0 else np.array([-c0 / c1])
    want = min(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0)
    assert abs(first_root(c0, c1, c2) - want) <= 1e-12 * want
    # twin: the larger root (where there are two positive ones) is a different answer
    positive = sorted(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0)
    if len(positive) == 2:
        assert abs(first_root(c0, c1, c2) - positive[1]) > 1e-3 * positive[1]


@pytest.mark.parametrize("c0, c1, c2", [(1.0, 1.0, 1.0), (1.0, -1.0, 1.0), (1.0, 0.0, 0.0)])
def test_first_root_without_a_positive_root_is_inf(c0, c1, c2):
    assert first_root(c0, c1, c2) == math.inf


def test_pair_onset_head_on_oblique_and_miss():
    gap, speed = 0.3 * R, 2.0
    reach = 2.0 * R
    d = reach + gap
    # head on: the gap closes at the approach speed
    t = pair_onset(d, 0.0, 0.0, d * d, reach, -speed, 0.0, 0.0)
    assert abs(t - gap / speed) <= 1e-12 * gap / speed
    # oblique, impact parameter b < reach: |d + u t| = reach at t = (d - sqrt(reach^2 - b^2)) / u
    b = 1.2 * R
    t = pair_onset(d, b, 0.0, d * d + b * b, reach, -speed, 0.0, 0.0)
    want = (d - math.sqrt(reach * reach - b * b)) / speed
    assert abs(t - want) <= 1e-12 * want
    # a near miss (b just above reach) never touches; moving apart never touches
    b = reach * (1.0 + 1e-9)
    assert pair_onset(d, b, 0.0, d * d + b * b, reach, -speed, 0.0, 0.0) == math.inf
    assert pair_onset(d, 0.0, 0.0, d * d, reach, speed, 0.0, 0.0) == math.inf
    # touching now
    assert pair_onset(0.99 * reach, 0.0, 0.0, (0.99 * reach) ** 2, reach, speed, 0.0, 0.0) == 0.0


def test_wall_onset_of_a_falling_sphere():
    floor = PlaneWall((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)).row(0)
    h, v0, g = 5.0 * R, 0.2, 9.81
    # from height h (gap h - R) thrown upwards at v0: gap(t) = h - R + v0 t - g t^2 / 2
    t = wall_onset(0.0, 0.0, h, 0.0, 0.0, v0, R, 0.0, 0.0, -g, floor)
    want = (v0 + math.sqrt(v0 * v0 + 2.0 * g * (h - R))) / g
    assert abs(t - want) <= 1e-12 * want
    # twin: without gravity it never lands
    assert wall_onset(0.0, 0.0, h, 0.0, 0.0, v0, R, 0.0, 0.0, 0.0, floor) == math.inf


def test_skin_time_moves_exactly_the_budget():
    budget, vmax, g = 1e-4, 0.3, 9.81
    t = skin_time(budget, vmax, g)
    assert abs(vmax * t + 0.5 * g * t * t - budget) <= 1e-15
    assert skin_time(0.0, vmax, g) == 0.0 and skin_time(budget, 0.0, 0.0) == math.inf


# -- the scheme -----------------------------------------------------------------------------------
def _sim(integrator=None, gravity=(0.0, 0.0, 0.0), walls=(), restitution=0.5, friction=0.3,
         threads=1):
    law = gf.LinearSpringDashpot(k_n=K_N, restitution=restitution, friction=friction)
    return gf.Simulation(gf.Domain((-0.02,) * 3, (0.02,) * 3), [gf.Material("glass", 2500.0)],
                         gf.ContactModel(law, law), gravity=gravity, walls=list(walls),
                         threads=threads, integrator=integrator, ordering=None)


def _binary(integrator=None, gap=1.0, offset=0.2, speed=1.0, threads=1):
    """Two spheres approaching with a gap of ``gap`` diameters, impact parameter ``offset``
    diameters (an oblique, frictional, sliding collision)."""
    sim = _sim(integrator, threads=threads)
    half = R * (1.0 + gap)
    sim.add_particles([[-half, 0.0, 0.0], [half, offset * 2 * R, 0.0]], R,
                      velocities=[[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
    return sim


def test_free_particle_follows_the_exact_parabola():
    sim = _sim(EulerFreeIntegrator(), gravity=G)
    x0, v0 = np.array([0.0, 0.0, 0.01]), np.array([0.3, -0.1, 0.5])
    sim.add_particles([x0], R, velocities=[v0])
    t_end = 0.02
    sim.run(time=t_end)
    g = np.array(G)
    exact_x = x0 + v0 * t_end + 0.5 * g * t_end ** 2
    exact_v = v0 + g * t_end
    assert sim.time == t_end
    # the free-flight steps are exact; each fixed step (the first one, which finds that
    # nothing touches, and the landing) adds symplectic Euler's g dt^2 / 2 to the position
    d = sim.integrator.diagnostics()
    assert d["free_steps"] > 0 and d["fine_steps"] <= 3
    tol_x = d["fine_steps"] * 0.5 * 9.81 * sim.dt ** 2 * 1.01 + 1e-16
    assert np.abs(sim.state.x[0] - exact_x).max() <= tol_x
    assert np.abs(sim.state.v[0] - exact_v).max() <= 1e-15
    assert sim.step_count < 0.02 * t_end / sim.dt     # (the skin sets the free steps' length)
    # twin: fixed Euler misses the parabola by g dt t / 2, far outside the tolerance
    euler = _sim(gravity=G)
    euler.add_particles([x0], R, velocities=[v0])
    euler.run(time=t_end)
    assert np.abs(euler.state.x[0] - exact_x).max() > 100 * tol_x


def test_binary_collision_with_a_gap_is_fixed_eulers():
    free = _binary(EulerFreeIntegrator())
    euler = _binary()
    t_end = 4e-3
    free.run(time=t_end)
    euler.run(time=t_end)
    dv = np.abs(free.state.v - euler.state.v).max()
    assert dv <= 1e-9                       # the same collision, round-off from the flight
    assert free.force_evaluations < 0.1 * euler.force_evaluations
    # it collided (the relative velocity turned) and momentum is conserved
    assert free.state.v[0, 0] < 0.0
    p = (free.state.mass[:, None] * free.state.v).sum(0)
    assert np.abs(p).max() <= 1e-15
    # twin: fixed Euler at another step gives a different collision, well outside 1e-9
    other = _binary()
    other.fixed_dt = 0.8 * euler.dt
    other.run(time=t_end)
    assert np.abs(other.state.v - euler.state.v).max() > 1e3 * 1e-9


@pytest.mark.parametrize("offset, touches", [(1.0 - 1e-6, True), (1.0 + 1e-6, False)])
def test_a_grazing_pair_is_never_jumped_over(offset, touches):
    free = _binary(EulerFreeIntegrator(), gap=3.0, offset=offset, speed=2.0)
    free.run(time=5e-3)
    deflected = bool(abs(free.state.v[0, 1]) > 0.0)
    assert deflected is touches
    if touches:
        euler = _binary(gap=3.0, offset=offset, speed=2.0)
        euler.run(time=5e-3)
        assert np.abs(free.state.v - euler.state.v).max() <= 1e-9


def test_a_bounce_on_the_floor_is_fixed_eulers():
    floor = PlaneWall((0.0, 0.0, -0.01), (0.0, 0.0, 1.0))
    runs = {}
    for name, integ in (("free", EulerFreeIntegrator()), ("euler", None)):
        sim = _sim(integ, gravity=G, walls=[floor], restitution=0.7)
        sim.add_particles([[0.0, 0.0, -0.01 + 4 * R]], R, velocities=[[0.05, 0.0, -0.3]])
        sim.run(time=0.015)
        runs[name] = sim
    free, euler = runs["free"], runs["euler"]
    assert free.integrator.diagnostics()["free_steps"] > 0
    vz_free, vz_euler = free.state.v[0, 2], euler.state.v[0, 2]
    assert vz_euler > 0.0                                # it bounced
    # the flights differ by Euler's drift g dt t / 2 at impact (a speed difference of order
    # g dt): the bounces agree to that
    assert abs(vz_free - vz_euler) <= 20 * 9.81 * euler.dt
    # twin: without the wall in the prediction the sphere would fall through the floor
    # (the bound is not vacuous: a fall through would change vz by about 0.6 m/s)
    assert abs(vz_free - (-0.3 - 9.81 * 0.015)) > 0.1


def _bouncing_ball(integrator, steps_per_call=None):
    floor = PlaneWall((0.0, 0.0, -0.01), (0.0, 0.0, 1.0))
    sim = _sim(integrator, gravity=G, walls=[floor], restitution=0.7)
    sim.add_particles([[0.0, 0.0, -0.01 + 4 * R]], R, velocities=[[0.05, 0.0, -0.3]])
    if steps_per_call is not None:
        sim.steps_per_call = steps_per_call
    return sim


@pytest.mark.parametrize("build", ["binary", "bounce"])
def test_the_compiled_loop_takes_the_steps_of_one_step_at_a_time(build):
    """Flights and contacts in one compiled call (euler_free_steps) make the decisions of the
    scheme's Python side taking one step per call: bitwise the same state, step count and
    counters."""
    def make(steps_per_call=None):
        if build == "binary":
            sim = _binary(EulerFreeIntegrator(), gap=2.0)
            if steps_per_call is not None:
                sim.steps_per_call = steps_per_call
            return sim, 4e-3
        return _bouncing_ball(EulerFreeIntegrator(), steps_per_call), 0.03

    loop, t_end = make()
    single, _ = make(steps_per_call=1)
    loop.run(time=t_end)
    single.run(time=t_end)
    for name in ("x", "v", "omega"):
        assert np.array_equal(loop.state.arrays[name], single.state.arrays[name]), name
    assert (loop.step_count, loop.force_evaluations) == (single.step_count,
                                                         single.force_evaluations)
    d = loop.integrator.diagnostics()
    assert d == single.integrator.diagnostics()
    assert d["free_steps"] >= 2                 # flights before and after the contacts
    # twin: a flight cut one fixed step shorter is another run
    shorter, _ = make(steps_per_call=1)
    integ = shorter.integrator
    possible = integ.free_steps_possible
    integ.free_steps_possible = lambda *a, **k: max(0, possible(*a, **k) - 1)
    shorter.run(time=t_end)
    assert not np.array_equal(loop.state.arrays["x"], shorter.state.arrays["x"])


def test_timed_hooks_see_the_times_of_fixed_euler():
    times = {}
    for name, integ in (("free", EulerFreeIntegrator()), ("euler", None)):
        sim = _binary(integ, gap=2.0)
        seen = []
        sim.add_hook(lambda s: seen.append(s.time), every_time=2.5e-4)
        sim.run(time=3e-3)
        times[name] = seen
    assert len(times["free"]) == len(times["euler"]) > 5
    assert np.abs(np.array(times["free"]) - np.array(times["euler"])).max() <= 1e-15


def test_a_hook_on_every_step_rules_free_flight_out():
    sim = _binary(EulerFreeIntegrator())
    sim.add_hook(lambda s: None)                           # sees every step
    sim.run(time=2e-3)
    assert sim.integrator.diagnostics()["free_steps"] == 0


def _lattice_gas(integrator, n_side=4, spacing=4.0, speed=0.5, seed=3):
    """n_side^3 spheres on a cubic lattice (``spacing`` radii apart: gap 1 diameter at 4),
    random velocities of magnitude ``speed`` [m/s]: pairs meet after free flights."""
    rng = np.random.default_rng(seed)
    sim = _sim(integrator)
    axis = (np.arange(n_side) - 0.5 * (n_side - 1)) * spacing * R
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    v = rng.normal(size=x.shape)
    v *= speed / np.linalg.norm(v, axis=1)[:, None]
    sim.add_particles(x, R, velocities=v)
    return sim


def test_the_displacement_bound_is_that_of_the_lists_own_skin():
    """Every run of fixed steps stops where a particle has used half of the skin of the list
    it runs on, also where a free flight widened the list or a contact narrowed it again
    (a bound from another skin would let a pair close unlisted)."""
    sim = _lattice_gas(EulerFreeIntegrator(), spacing=3.0)
    backend = sim.backend
    calls = []

    def spy(inner):
        def run(system, terms, dt, k_max, t, t_stop, t_end, eps_end, disp2_limit, *args, **kw):
            calls.append((disp2_limit, (0.5 * system.neighbors.skin) ** 2))
            return inner(system, terms, dt, k_max, t, t_stop, t_end, eps_end, disp2_limit,
                         *args, **kw)
        return run

    backend.euler_steps = spy(backend.euler_steps)
    backend.euler_free_steps = spy(backend.euler_free_steps)
    sim.run(time=4e-3)
    integ = sim.integrator
    assert integ.free_steps > 0 and integ.fine_steps > 0 and integ.rebuilds > 1
    skins = {own for _, own in calls}
    assert len(skins) > 1                      # runs on the widened and on the own skin
    assert all(limit == own for limit, own in calls)
    # twin: the bound of the widest list the run used, applied to every run, is another one
    widest = max(skins)
    assert any(widest != own for _, own in calls)


def test_euler_free_bitwise_restart(tmp_path):
    t_half = 1.5e-3
    a = _binary(EulerFreeIntegrator(), gap=2.0)
    a.run(time=t_half)                       # the same landing on t_half as the restarted run
    a.run(time=t_half)
    b = _binary(EulerFreeIntegrator(), gap=2.0)
    b.run(time=t_half)
    path = tmp_path / "free.h5"
    write_checkpoint(path, b)
    c = _sim(EulerFreeIntegrator())
    c.expect_particles(R)
    restore_checkpoint(path, c)
    c.run(time=t_half)
    for name in ("x", "v", "omega"):
        assert np.array_equal(a.state.arrays[name], c.state.arrays[name]), name
    assert (a.step_count, a.force_evaluations) == (c.step_count, c.force_evaluations)
    assert a.integrator.diagnostics() == c.integrator.diagnostics()
    # twin: without the integrator's record the restored scheme's counters start from zero
    # (the state itself tells whether anything touches, so the path may be the same)
    with h5py.File(path, "r+") as f:
        del f["integrator"]
    d = _sim(EulerFreeIntegrator())
    d.expect_particles(R)
    restore_checkpoint(path, d)
    d.run(time=t_half)
    assert a.integrator.diagnostics() != d.integrator.diagnostics()


CASE = """
[domain]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.01]

[materials.glass]
density = 2500.0

[contacts.particle_particle]
k_n = 1000.0
restitution = 0.9

[[particles]]
kind = "lattice"
spacing = 0.0025
radius = 0.001

[time]
end_time = 0.01
scheme = "euler-free"
"""


def test_case_file_selects_euler_free():
    from grainflow.io.case_loader import build_simulation, load_case_text
    sim = build_simulation(load_case_text(CASE), threads=1)
    assert isinstance(sim.integrator, EulerFreeIntegrator)
    # twin: without the key the scheme is fixed Euler
    plain = build_simulation(load_case_text(CASE.replace('scheme = "euler-free"\n', "")),
                             threads=1)
    assert not isinstance(plain.integrator, EulerFreeIntegrator)
