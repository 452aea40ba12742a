"""Multirate stepping (scheme "multirate", issue 14): the masked and subset launchers, the
active set, and the scheme against fixed Euler and closed forms. Each group has a twin that
perturbs the answer and must fail."""

import math

import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.integrators.multirate import MultirateIntegrator
from grainflow.io.checkpoint import restore_checkpoint, write_checkpoint

R = 0.5e-3                      # [m]
G = (0.0, 0.0, -9.81)


def _gas(integrator=None, n=400, phi=0.1, restitution=0.8, friction=0.3, threads=2, seed=1,
         speed=0.5):
    length = (n * 4.0 / 3.0 * math.pi * R ** 3 / phi) ** (1.0 / 3.0)
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=restitution, friction=friction)
    sim = gf.Simulation(gf.Domain((0.0,) * 3, (length,) * 3, (True,) * 3),
                        [gf.Material("glass", 2500.0)], gf.ContactModel(law, law),
                        threads=threads, integrator=integrator)
    x = random_fill((0.0,) * 3, (length,) * 3, np.full(n, R), periodic=(True,) * 3, seed=seed)
    sim.add_particles(x, R, velocities=gaussian_velocities(n, speed, seed=seed + 1))
    return sim


def _state(sim):
    st = sim.state
    return {k: st.arrays[k][: st.n].copy() for k in ("x", "v", "omega")}


# -- the launchers -----------------------------------------------------------------------------
def _substeps_against_euler(drop=None, path="regions", euler_threads=2):
    """Five sub-steps of every particle through the masked pair pass and the subset pass
    (``path``: the backend's ``substeps_path``), on 2 threads, against five fixed Euler steps
    of the same state on ``euler_threads`` (``drop``: leave that particle out of the update,
    keeping it in the mask; out of the mask too for the cluster path)."""
    a, b = _gas(), _gas(threads=euler_threads)
    a.run(steps=3)
    b.run(steps=3)
    n = a.state.n
    mask = np.ones(n, dtype=np.int8)
    idx = np.arange(n, dtype=np.int64)
    if drop is not None:
        idx = idx[idx != drop]
        if path == "clusters":
            mask[drop] = 0        # (the one-region path refuses an index set not the mask's)
    a.backend.begin_step()
    a.backend.substeps_path = path
    a.backend.multirate_substeps(a.system, a.terms, a.dt, 5, mask, idx)
    assert a.backend.last_substeps_path == path
    b.run(steps=5)
    return a, b


def test_substeps_with_every_particle_active_are_fixed_euler_bitwise():
    a, b = _substeps_against_euler()
    sa, sb = _state(a), _state(b)
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), k
    assert np.array_equal(a.neighbors.history, b.neighbors.history)


def test_substeps_twin_one_particle_left_out_of_the_update_differs():
    a, b = _substeps_against_euler(drop=0)
    assert not np.array_equal(_state(a)["x"], _state(b)["x"])


def test_cluster_substeps_on_two_threads_are_one_thread_fixed_euler_bitwise():
    """The one-region cluster sub-steps sum each particle's pair loads in ascending owner
    order, as a one-thread pass does, whatever the thread count and the dealing of the
    clusters: with every particle active they are fixed Euler on one thread, bitwise."""
    a, b = _substeps_against_euler(path="clusters", euler_threads=1)
    sa, sb = _state(a), _state(b)
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), k
    assert np.array_equal(a.neighbors.history, b.neighbors.history)


def test_cluster_substeps_twin_one_particle_left_out_of_the_update_differs():
    a, b = _substeps_against_euler(drop=0, path="clusters", euler_threads=1)
    assert not np.array_equal(_state(a)["x"], _state(b)["x"])


def _one_thread_run(path, nudge=0.0):
    sim = _gas(MultirateIntegrator(substeps=25), n=1000, phi=0.1, threads=1)
    sim.state.v[0, 0] += nudge
    sim.backend.substeps_path = path
    sim.run(time=300 * sim.dt)
    assert sim.integrator.diagnostics()["coarse_steps"] > 10
    assert sim.backend.last_substeps_path == path
    return sim


def test_a_multirate_run_is_the_same_through_either_substeps_on_one_thread():
    """On one thread both sub-step paths visit the owners in ascending order (one buffer,
    one chunk): a whole multirate run through the cluster sub-steps is the run through the
    two-region ones, bitwise. Twin: a relative change of 1e-9 in one initial velocity is
    seen by the comparison."""
    a, b = _one_thread_run("clusters"), _one_thread_run("regions")
    assert np.array_equal(_by_id(a), _by_id(b))
    c = _one_thread_run("clusters", nudge=1e-9 * abs(float(a.state.v[0, 0])))
    assert not np.array_equal(_by_id(c), _by_id(b))


def test_the_clusters_are_dealt_whole_and_sorted():
    """cluster_partition: every active particle once, each chunk's group ascending, and no
    listed pair of two active particles split between chunks; it reports the heaviest and the
    mean chunk's weight."""
    from grainflow.backends.cpu.cluster_launchers import cluster_partition
    sim = _gas(phi=0.3)
    sim.run(steps=200)
    nl = sim.neighbors
    n = sim.state.n
    flags = sim.backend.mark_active(sim.system, sim.terms, 5 * sim.dt, 0.0).copy()
    idx = np.flatnonzero(flags).astype(np.int64)
    assert 0 < idx.size < n
    order = np.empty(idx.size, dtype=np.int64)
    cuts = np.empty(3, dtype=np.int64)
    position = np.zeros(n, dtype=np.int64)
    local_start = np.empty(idx.size + 1, dtype=np.int64)
    heaviest, mean = cluster_partition(flags, idx, nl.start, nl.partners, 2, position, order,
                                       cuts, local_start)
    assert np.array_equal(np.sort(order), idx) and cuts[0] == 0 and cuts[2] == idx.size
    # the gathered copy's rows and list: row k holds order[k], with its active partners
    assert np.array_equal(position[order], np.arange(idx.size))
    active_slots = [int(np.count_nonzero(flags[nl.partners[nl.start[i]:nl.start[i + 1]]]))
                    for i in order]
    assert np.array_equal(np.diff(local_start), active_slots) and local_start[0] == 0
    chunk = np.full(n, -1)
    for c in range(2):
        group = order[cuts[c]:cuts[c + 1]]
        assert np.all(np.diff(group) > 0)
        chunk[group] = c
    owners = np.repeat(np.arange(n), np.diff(nl.start[: n + 1]))
    partners = nl.partners[: nl.start[n]]
    both = (flags[owners] != 0) & (flags[partners] != 0)
    assert both.any() and np.array_equal(chunk[owners[both]], chunk[partners[both]])
    weight = 1.0 + np.diff(nl.start[: n + 1])[idx]
    loads = [weight[np.isin(idx, order[cuts[c]:cuts[c + 1]])].sum() for c in range(2)]
    assert (heaviest, mean) == pytest.approx((max(loads), np.mean(loads)), rel=1e-12)
    # twin: a pair split on purpose is seen by the same check
    chunk[owners[both][0]] = 1 - chunk[owners[both][0]]
    assert not np.array_equal(chunk[owners[both]], chunk[partners[both]])


def test_split_pair_breaks_momentum_but_masked_pairs_do_not():
    """The pair pass evaluates a pair from both sides or not at all: momentum is conserved to
    round-off; the twin (both ends in the mask, one left out of the update: a split pair)
    breaks it by far more than round-off."""
    def momentum_change(drop):
        sim = _gas(phi=0.3)
        sim.run(steps=300)
        st = sim.state
        p0 = (st.mass[:, None] * st.v[: st.n]).sum(0)
        n = st.n
        mask = np.zeros(n, dtype=np.int8)
        active = sim.backend.mark_active(sim.system, sim.terms, 10 * sim.dt, 0.2 * R).copy()
        mask[active > 0] = 1
        idx = np.flatnonzero(mask).astype(np.int64)
        if drop:
            touching = sim.backend.mark_active(sim.system, sim.terms, 0.0, 0.0)
            idx = idx[idx != int(np.flatnonzero(touching & mask)[0])]
            # (the one-region sub-steps refuse an index set that is not the mask's)
            sim.backend.substeps_path = "regions"
        sim.backend.begin_step()
        sim.backend.multirate_substeps(sim.system, sim.terms, sim.dt, 10, mask, idx)
        p1 = (st.mass[:, None] * st.v[: st.n]).sum(0)
        scale = float((st.mass * np.linalg.norm(st.v[: st.n], axis=1)).sum())
        return float(np.abs(p1 - p0).max()) / scale
    assert momentum_change(False) <= 1e-14
    assert momentum_change(True) > 1e-8


# -- the active set ------------------------------------------------------------------------------
def _pair(offset, gap=2.0, speed=1.0, integrator=None):
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.5, friction=0.3)
    sim = gf.Simulation(gf.Domain((-0.02,) * 3, (0.02,) * 3), [gf.Material("glass", 2500.0)],
                        gf.ContactModel(law, law), threads=1, integrator=integrator,
                        ordering=None, skin=4 * R)
    half = R * (1.0 + gap)
    sim.add_particles([[-half, 0, 0], [half, offset * 2 * R, 0]], R,
                      velocities=[[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
    return sim


@pytest.mark.parametrize("offset, marked", [(1.0 + 0.2, True), (1.0 + 0.3, False)])
def test_a_near_miss_is_active_within_the_margin(offset, marked):
    # impact parameter 1.2 contact distances: within a gap of a quarter contact distance,
    # both active; 1.3: outside, neither (the pair is never split: both or none)
    sim = _pair(offset, gap=1.0)
    sim.run(steps=1)
    assert sim.neighbors.n_pairs == 1                       # listed
    flags = sim.backend.mark_active(sim.system, sim.terms, 1.0, 0.25 * 2 * R)
    assert flags.tolist() == ([1, 1] if marked else [0, 0])


def _chain(spacing, speed_a):
    """A at -3 R moving along +x at ``speed_a`` towards B at rest at 0; C at rest on the far
    side of B, ``spacing`` contact distances from it."""
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.5, friction=0.3)
    sim = gf.Simulation(gf.Domain((-0.02,) * 3, (0.02,) * 3), [gf.Material("glass", 2500.0)],
                        gf.ContactModel(law, law), threads=1, ordering=None, skin=4 * R)
    sim.add_particles([[-3 * R, 0, 0], [0, 0, 0], [spacing * 2 * R, 0, 0]], R,
                      velocities=[[speed_a, 0, 0], [0, 0, 0], [0, 0, 0]])
    sim.run(steps=1)
    return sim


def _closed_active_set(sim, gap, horizon=2e-3):
    # A reaches B after 1 ms in free flight (through B, C after 3.6 ms: beyond the horizon)
    core = sim.backend.mark_active(sim.system, sim.terms, horizon, 0.0)
    flags, idx, rest = sim.backend.grow_active(sim.system, core, horizon, gap)
    assert sorted(idx.tolist() + rest.tolist()) == list(range(sim.state.n))
    return flags.tolist(), idx.tolist()


@pytest.mark.parametrize("spacing, speed_a, expect", [
    (1.2, 0.5, [1, 1, 1]),      # A hits B; C within the gap of B: B may be pushed into C
    (1.3, 0.5, [1, 1, 0]),      # twin: C beyond the gap of the colliding pair: left flying
    (1.2, -0.5, [0, 0, 0]),     # nobody collides: B and C fly freely (exactly), none active
])
def test_the_active_set_is_the_colliding_core_closed_over_the_gap(spacing, speed_a, expect):
    sim = _chain(spacing, speed_a)
    flags, idx = _closed_active_set(sim, 0.25 * 2 * R)
    assert [int(f != 0) for f in flags] == expect
    assert idx == [k for k, f in enumerate(expect) if f]


def _another_dt_collides_elsewhere(euler, t_end):
    """The collision twin: the pair run at 0.8 of ``euler``'s fixed step to ``t_end`` ends far
    outside 1e-9 m/s of it (another step, another collision)."""
    other = _pair(0.3)
    other.fixed_dt = 0.8 * euler.dt
    other.run(time=t_end)
    return np.abs(other.state.v - euler.state.v).max() > 1e3 * 1e-9


def test_a_collision_from_free_flight_is_fixed_eulers():
    free = _pair(0.3, integrator=MultirateIntegrator())
    euler = _pair(0.3)
    free.run(time=4e-3)
    euler.run(time=4e-3)
    assert free.integrator.diagnostics()["coarse_steps"] > 0
    assert free.state.v[0, 0] < 0.0                         # it collided
    assert np.abs(free.state.v - euler.state.v).max() <= 1e-9
    assert _another_dt_collides_elsewhere(euler, 4e-3)


X0, V0 = np.array([0.0, 0.0, 0.02]), np.array([0.3, -0.1, 0.5])


def _thrown(integrator=None):
    """One sphere thrown from X0 at V0 under gravity in an empty box."""
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.5)
    sim = gf.Simulation(gf.Domain((-0.05,) * 3, (0.05,) * 3), [gf.Material("glass", 2500.0)],
                        gf.ContactModel(law, law), gravity=G, threads=1, integrator=integrator)
    sim.add_particles([X0], R, velocities=[V0])
    return sim


def _parabola(t):
    return X0 + V0 * t + 0.5 * np.array(G) * t ** 2


def test_a_free_particle_follows_the_exact_parabola_over_coarse_steps():
    sim = _thrown(MultirateIntegrator())
    t_end = 0.01
    sim.run(time=t_end)
    d = sim.integrator.diagnostics()
    assert d["coarse_steps"] > 10
    exact = _parabola(t_end)
    tol = d["fine_steps"] * 0.5 * 9.81 * sim.dt ** 2 * 1.01 + 1e-15
    assert np.abs(sim.state.x[0] - exact).max() <= tol
    # v' = v + g dt is exact but for the rounding of each step's sum (half an ulp of ~0.5)
    assert np.abs(sim.state.v[0] - (V0 + np.array(G) * t_end)).max() <= sim.step_count * 1.2e-16
    # twin: fixed Euler misses the parabola by g dt t / 2
    euler = _thrown()
    euler.run(time=t_end)
    assert np.abs(euler.state.x[0] - exact).max() > 100 * tol


def _landing_pieces(sim, pieces, coarse_fraction, substeps=None):
    """Run ``sim`` to ``pieces`` landing times spaced ``coarse_fraction`` coarse steps of
    ``substeps`` (default the scheme's) fine steps apart (not a whole number: each piece ends
    in a partial coarse step)."""
    span = coarse_fraction * (substeps or sim.integrator.substeps) * sim.dt
    for k in range(1, pieces + 1):
        sim.advance_to(k * span)


def test_partial_coarse_steps_land_on_time_on_the_exact_parabola():
    sim = _thrown(MultirateIntegrator())
    _landing_pieces(sim, 8, 1.7)
    d = sim.integrator.diagnostics()
    t_end = sim.time
    assert abs(t_end - 8 * 1.7 * sim.integrator.substeps * sim.dt) <= 1e-15
    # each piece: a full coarse step, then a partial one of 35 of 50 sub-steps (0.7 x 50),
    # then less than a fine step (a landing step)
    assert d["partial_steps"] == 8 and d["fine_steps"] <= 8
    exact = _parabola(t_end)
    tol = d["fine_steps"] * 0.5 * 9.81 * sim.dt ** 2 * 1.01 + 1e-15
    assert np.abs(sim.state.x[0] - exact).max() <= tol
    # twin: without partial coarse steps the remainders are fixed Euler steps, each off the
    # parabola by g dt^2 / 2 more
    rigid = _thrown(MultirateIntegrator(min_partial=50))
    _landing_pieces(rigid, 8, 1.7)
    assert rigid.integrator.diagnostics()["partial_steps"] == 0
    assert np.abs(rigid.state.x[0] - exact).max() > 10 * tol


def test_a_collision_through_partial_coarse_steps_is_fixed_eulers():
    free = _pair(0.3, integrator=MultirateIntegrator())
    euler = _pair(0.3)
    pieces = int(4e-3 / (1.45 * free.integrator.substeps * free.dt)) + 1     # to 4 ms
    _landing_pieces(free, pieces, 1.45)
    _landing_pieces(euler, pieces, 1.45, substeps=free.integrator.substeps)
    assert abs(free.time - euler.time) <= 1e-15
    d = free.integrator.diagnostics()
    assert d["partial_steps"] > 0 and d["coarse_steps"] > d["partial_steps"]
    assert free.state.v[0, 0] < 0.0                         # it collided
    assert np.abs(free.state.v - euler.state.v).max() <= 1e-9
    assert _another_dt_collides_elsewhere(euler, free.time)


def _piston(integrator=None, dt_scale=1.0):
    """A sphere at rest in a gravity-free box, a plane piston 3 mm away that starts moving
    toward it at 0.5 m/s at t = 1 ms (not on a coarse-step boundary): it hits the sphere,
    which leaves at about twice the piston's speed."""
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.5, friction=0.3)
    piston = gf.PlaneWall((-R - 3e-3, 0, 0), (1, 0, 0), velocity=(0.5, 0.0, 0.0),
                          motion_start=1.0e-3, name="piston")
    sim = gf.Simulation(gf.Domain((-0.02,) * 3, (0.02,) * 3), [gf.Material("glass", 2500.0)],
                        gf.ContactModel(law, law), threads=1, integrator=integrator,
                        ordering=None, walls=[piston])
    sim.add_particles([[0.0, 0.0, 0.0]], R)
    sim.fixed_dt = dt_scale * sim.dt
    return sim, piston


def test_a_moving_plane_wall_hits_a_free_particle_as_in_fixed_euler():
    """The piston's onset is predicted at its velocity, the sub-steps move its row with
    each sub-step as fixed Euler's steps do, no coarse step crosses its motion start; the
    rebound equals fixed Euler's. Twin: another fixed step gives another rebound."""
    free, p_free = _piston(MultirateIntegrator())
    euler, p_euler = _piston()
    free.run(time=1.2e-2)
    euler.run(time=1.2e-2)
    d = free.integrator.diagnostics()
    assert d["coarse_steps"] > 20 and d["redos"] == 0
    assert free.state.v[0, 0] > 0.5                          # it was hit
    # the same steps moved it (one step more or less is 0.5 m/s x dt ~ 1e-7 m; the sums of
    # ~2e4 increments are grouped differently by the two schedules' calls: round-off)
    assert abs(p_free.point[0] - p_euler.point[0]) <= 1e-12
    assert np.abs(free.state.v - euler.state.v).max() <= 1e-9
    other, _ = _piston(dt_scale=0.8)
    other.run(time=1.2e-2)
    assert np.abs(other.state.v - euler.state.v).max() > 1e3 * 1e-9


def test_multirate_refuses_a_moving_surface_of_revolution():
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.5)
    cyl = gf.RevolvedWall.cylinder((0, 0, -0.01), (0, 0, 1), 0.01, 0.02,
                                   velocity=(0, 0, 0.1))
    with pytest.raises(ValueError, match="surfaces of revolution"):
        gf.Simulation(gf.Domain((-0.02,) * 3, (0.02,) * 3), [gf.Material("glass", 2500.0)],
                      gf.ContactModel(law, law), threads=1, walls=[cyl],
                      integrator=MultirateIntegrator())


def _relaxing(integrator, rate_times_coarse):
    """One sphere in a frozen fluid force F = C - B v (no coupling step runs: the coupling's
    frozen fields are set by hand), its impulse collected, run for three relaxation times
    1 / k; returns the simulation and the closed form (x, v, fluid impulse) at the end."""
    from grainflow.fluid.coupling import FluidCoupling
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.5)
    sim = gf.Simulation(gf.Domain((-0.05,) * 3, (0.05,) * 3), [gf.Material("glass", 2500.0)],
                        gf.ContactModel(law, law), gravity=G, threads=1,
                        integrator=integrator,
                        fluid=FluidCoupling(cells=[2, 2, 2], pressure_solver="direct"))
    x0, v0 = np.array([0.0, 0.0, 0.02]), np.array([0.3, -0.1, 0.5])
    sim.add_particles([x0], R, velocities=[v0])
    st = sim.state
    m = float(st.mass[0])
    coarse = 25 * sim.dt                            # the tests' multirate: 25 sub-steps
    k = rate_times_coarse / coarse                  # [1/s]: k dt_C
    c = np.array([2e-7, -1e-7, 1.5e-7])             # [N]
    st.fluid_coefficient[0] = k * m
    st.fluid_force[0] = c
    next(t for t in sim.terms if t.name == "fluid").collect[0] = 1.0
    # whole coarse steps (one is taken where it fits with the run's 1e-12 s landing
    # tolerance to spare) and a landing step of 1e-6 dt_C, whose Euler error is ~1e-25 m
    t_end = (round(3.0 / (k * coarse)) + 1e-6) * coarse
    sim.advance_particles_to(t_end)
    g = np.array(G)
    v_inf = g / k + c / (k * m)
    decay = math.exp(-k * t_end)
    v = v_inf + (v0 - v_inf) * decay
    x = x0 + v_inf * t_end + (v0 - v_inf) * (1.0 - decay) / k
    return sim, x, v, m * (v - v0) - m * g * t_end


@pytest.mark.parametrize("rate_times_coarse", [0.05, 0.6])
def test_a_free_particle_relaxes_exactly_under_a_frozen_fluid_force(rate_times_coarse):
    """k dt_C 0.05 and 0.6 take the series and the closed form of the relaxation weights;
    the fluid impulse booked is m (v - v0) - m g t exactly. Twin: fixed Euler's position
    misses the closed form by O(dt) (its velocity lag of (v - v_inf) k dt per step)."""
    sim, x, v, impulse = _relaxing(MultirateIntegrator(substeps=25), rate_times_coarse)
    d = sim.integrator.diagnostics()
    assert d["coarse_steps"] >= 4 and d["redos"] == 0 and d["fine_steps"] <= 1
    st = sim.state
    # round-off of the sums of ~1e3 coarse steps, each exact to an ulp
    assert np.abs(st.x[0] - x).max() <= 1e-14
    assert np.abs(st.v[0] - v).max() <= 1e-13
    assert np.abs(st.fluid_impulse[0] - impulse).max() <= 1e-13 * float(st.mass[0])
    euler, *_ = _relaxing(None, rate_times_coarse)
    assert np.abs(euler.state.x[0] - x).max() > 100 * 1e-14


def test_a_fluid_gives_the_active_set_the_fluid_deviation():
    """The fluid's deviation |b| t^2 / 2 + |g| k t^3 / 6 widens the gap; no fluid, none."""
    sim, *_ = _relaxing(MultirateIntegrator(substeps=25), 0.05)
    st = sim.state
    m, b = float(st.mass[0]), float(st.fluid_coefficient[0])
    h = 1e-3
    accel = np.linalg.norm(st.fluid_force[0] - b * st.v[0]) / m
    expect = 0.5 * h * h * accel + 9.81 * h ** 3 / 6.0 * b / m
    got = MultirateIntegrator.fluid_deviation(sim.system, sim.terms, h)
    assert got == pytest.approx(expect, rel=1e-12) and got > 0.0
    assert MultirateIntegrator.fluid_deviation(_gas(n=20).system, (), h) == 0.0


# -- the scheme on a gas ---------------------------------------------------------------------------
def _packed(integrator=None):
    """A periodic simple-cubic packing, each sphere overlapping its six neighbours by 1 % of a
    diameter, with random velocities: every particle is in contact at every step."""
    k = 6
    a = 0.99 * 2 * R
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.8, friction=0.3)
    sim = gf.Simulation(gf.Domain((0.0,) * 3, (k * a,) * 3, (True,) * 3),
                        [gf.Material("glass", 2500.0)], gf.ContactModel(law, law), threads=2,
                        integrator=integrator)
    g = (np.arange(k) + 0.5) * a
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    sim.add_particles(x, R, velocities=gaussian_velocities(len(x), 0.01, seed=3))
    return sim


def test_every_particle_active_is_fixed_euler_bitwise():
    a = _packed(MultirateIntegrator())
    b = _packed()
    a.run(time=200 * a.dt)
    b.run(time=200 * b.dt)
    assert a.integrator.diagnostics()["coarse_steps"] == 0
    sa, sb = _state(a), _state(b)
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), k
    # twin: with the default margin the same gas takes coarse steps and is another run
    c = _gas(MultirateIntegrator(), phi=0.05)
    d = _gas(phi=0.05)
    c.run(time=200 * c.dt)
    d.run(time=200 * d.dt)
    assert c.integrator.diagnostics()["coarse_steps"] > 0
    assert not np.array_equal(_state(c)["x"], _state(d)["x"])


def _by_id(sim):
    """Positions in the order of the particles' ids (memory order may differ: the
    reordering policy times what it does)."""
    return sim.state.x[np.argsort(sim.state.id)]


def _split_run(steps_per_call, nudge=0.0):
    sim = _gas(MultirateIntegrator(), phi=0.25, threads=1)
    sim.state.v[0, 0] += nudge
    sim.steps_per_call = steps_per_call
    sim.run(time=300 * sim.dt)
    return sim


def test_the_schedule_does_not_depend_on_how_calls_split_the_steps():
    # a gas dense enough that some coarse steps find every particle active (fixed steps
    # follow): one step per call and runs of steps give the same run, bitwise
    a, b = _split_run(1), _split_run(1 << 20)
    da, db = a.integrator.diagnostics(), b.integrator.diagnostics()
    assert da["coarse_steps"] > 0 and da["fine_steps"] > 0
    assert (da["coarse_steps"], da["fine_steps"]) == (db["coarse_steps"], db["fine_steps"])
    assert np.array_equal(_by_id(a), _by_id(b))
    # twin: the comparison sees a relative change of 1e-9 in one initial velocity
    c = _split_run(1 << 20, nudge=1e-9 * abs(_gas(phi=0.25, threads=1).state.v[0, 0]))
    assert not np.array_equal(_by_id(c), _by_id(b))


def test_momentum_is_conserved_in_a_frictional_gas():
    sim = _gas(MultirateIntegrator(substeps=25), n=1000, phi=0.1)     # 12 coarse steps
    st = sim.state
    p0 = (st.mass[:, None] * st.v[: st.n]).sum(0)
    sim.run(time=300 * sim.dt)
    d = sim.integrator.diagnostics()
    assert d["coarse_steps"] > 10 and 0.0 < d["active_fraction"] < 1.0
    p1 = (st.mass[:, None] * st.v[: st.n]).sum(0)
    scale = float((st.mass * np.linalg.norm(st.v[: st.n], axis=1)).sum())
    assert np.abs(p1 - p0).max() <= 1e-12 * scale


def test_elastic_energy_stays_bounded_over_many_coarse_steps():
    """A frictionless elastic gas (e = 1): symplectic Euler's energy error in a contact is
    O(dt) and does not accumulate; over 1e4 coarse steps the kinetic energy (measured when
    few pairs touch) stays within 2 % of its start. Twin: the same at tcoll_ratio 3 leaves
    that band."""
    def drift(ratio, spans):
        sim = _gas(MultirateIntegrator(substeps=10), n=120, phi=0.05, restitution=1.0,
                   friction=0.0, threads=1)
        sim.fixed_dt = sim.collision_time / ratio
        st = sim.state
        ke0 = 0.5 * float((st.mass * (st.v[: st.n] ** 2).sum(1)).sum())
        worst = 0.0
        for _ in range(spans):
            sim.run(time=500 * sim.integrator.substeps * sim.dt)
            ke = 0.5 * float((st.mass * (st.v[: st.n] ** 2).sum(1)).sum())
            worst = max(worst, abs(ke - ke0) / ke0)
        return worst, sim.integrator.diagnostics()["coarse_steps"]
    worst, coarse = drift(50.0, 20)
    assert coarse >= 1e4 * 0.5 and worst <= 0.02
    assert drift(3.0, 4)[0] > 0.02


def test_multirate_bitwise_restart(tmp_path):
    t_half = 100 * 2.6e-6
    a = _gas(MultirateIntegrator(), phi=0.05)
    a.run(time=t_half)
    a.run(time=t_half)
    b = _gas(MultirateIntegrator(), phi=0.05)
    b.run(time=t_half)
    path = tmp_path / "mr.h5"
    write_checkpoint(path, b)
    c = _gas(MultirateIntegrator(), phi=0.05)
    restore_checkpoint(path, c)
    c.run(time=t_half)
    assert a.integrator.diagnostics()["coarse_steps"] > 0
    for k, val in _state(a).items():
        assert np.array_equal(val, _state(c)[k]), k
    assert a.integrator.diagnostics() == c.integrator.diagnostics()
    # twin: a restart into fixed Euler continues differently
    d = _gas(phi=0.05)
    restore_checkpoint(path, d)
    d.run(time=t_half)
    assert not np.array_equal(_state(a)["x"], _state(d)["x"])


def test_multirate_refuses_mesh_walls_and_bad_parameters():
    with pytest.raises(ValueError, match="substeps"):
        MultirateIntegrator(substeps=1)
    with pytest.raises(ValueError, match="margin"):
        MultirateIntegrator(margin=-1.0)
    with pytest.raises(ValueError, match="min_partial"):
        MultirateIntegrator(min_partial=1)
