"""Several Euler steps in one backend call (``Simulation.steps_per_call``): the same results as
one call per step, bitwise, with hooks, rebuilds, landing on a time and the state checks."""

import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import random_fill
from grainflow.geometry.outlets import Outlet
from grainflow.simulation import Simulation, SimulationError

FIELDS = ("x", "v", "omega", "force", "torque", "wall_history")


def settling_box(steps_per_call: int, n: int = 400, threads: int = 2, dt_scale: float = 1.0,
                 ordering="cell") -> Simulation:
    """Frictional spheres with rolling resistance falling onto a floor, periodic in x and y
    (contacts, wall contacts, periodic images, rebuilds and reorderings within 2,000 steps)."""
    mat = gf.Material("glass", 2500.0)
    law = gf.LinearSpringDashpot(k_n=200.0, restitution=0.6, friction=0.4, rolling_friction=0.05)
    dom = gf.Domain((0, 0, 0), (0.01, 0.01, 0.02), (True, True, False))
    walls = [gf.PlaneWall((0, 0, 0), (0, 0, 1)), gf.PlaneWall((0, 0, 0.02), (0, 0, -1))]
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), gravity=(0, 0, -9.81), walls=walls,
                        threads=threads, ordering=ordering)
    r = np.full(n, 0.4e-3)
    sim.add_particles(random_fill((0, 0, 0), (0.01, 0.01, 0.005), r,
                                  periodic=(True, True, False), seed=4), r,
                      velocities=np.random.default_rng(5).normal(0, 0.3, (n, 3)))
    if dt_scale != 1.0:
        sim.fixed_dt = sim.dt * dt_scale
    sim.steps_per_call = steps_per_call
    return sim


def scripted_run(sim: Simulation) -> dict:
    """Steps, then a time to land on, with a time hook, a step hook and a count of commits."""
    seen = {"time_hook": [], "step_hook": [], "commits": 0}
    sim.add_hook(lambda s: seen["time_hook"].append((s.step_count, s.time)), every_time=3.1e-4)
    sim.add_hook(lambda s: seen["step_hook"].append(s.step_count), "pre_force", every_steps=77)
    real_commit = sim._commit

    def commit(*args, **kw):
        seen["commits"] += 1
        real_commit(*args, **kw)
    sim._commit = commit
    sim.run(steps=1500)
    sim.run(time=2.345e-3)
    return seen


def assert_same_run(a: Simulation, b: Simulation) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(a.state.arrays[name], b.state.arrays[name], err_msg=name)
    np.testing.assert_array_equal(a.neighbors.history, b.neighbors.history)
    np.testing.assert_array_equal(a.state.id, b.state.id)
    assert (a.time, a.step_count, a.force_evaluations) == (b.time, b.step_count,
                                                           b.force_evaluations)
    assert a.neighbors.rebuilds == b.neighbors.rebuilds


def test_steps_in_one_call_equal_one_call_per_step_bitwise():
    one = settling_box(1)
    many = settling_box(1024)
    seen_one = scripted_run(one)
    seen_many = scripted_run(many)
    assert_same_run(one, many)
    assert one.diagnostics()["contacts"] >= 5 and one.diagnostics()["wall_contacts"] >= 1
    assert one.neighbors.rebuilds > 20 and one.reorderer.reorders == many.reorderer.reorders > 1
    assert seen_one["time_hook"] == seen_many["time_hook"] and len(seen_one["time_hook"]) > 5
    assert seen_one["step_hook"] == seen_many["step_hook"] and len(seen_one["step_hook"]) > 10
    assert seen_one["commits"] == one.step_count
    assert seen_many["commits"] < one.step_count / 4        # the steps did run in runs


def test_twin_a_one_ulp_longer_step_is_seen():
    """The comparison sees a change of one unit in the last place of dt."""
    a = settling_box(1024)
    b = settling_box(1024, dt_scale=1.0 + 2.3e-16)
    assert b.dt != a.dt
    scripted_run(a)
    scripted_run(b)
    with pytest.raises(AssertionError):
        assert_same_run(a, b)


def test_an_every_step_hook_keeps_one_call_per_step():
    sim = settling_box(1024, ordering=None)
    counted = []
    sim.add_hook(lambda s: counted.append(s.step_count))
    calls = []
    real_commit = sim._commit
    sim._commit = lambda *a, **k: (calls.append(1), real_commit(*a, **k))
    sim.run(steps=200)
    assert len(calls) == 200 and counted == list(range(1, 201))


def test_auto_ordering_times_every_step_but_a_fixed_method_only_acts_at_rebuilds():
    fixed = settling_box(1024, ordering="morton")
    auto = settling_box(1024, ordering="auto")
    assert [h.only_at_rebuilds for h in fixed.hooks] == [True]
    assert [h.only_at_rebuilds for h in auto.hooks] == [False]


def test_a_particle_leaving_the_box_stops_both_at_the_same_step():
    """No floor: a sphere falls out of the non-periodic z extent; the error names the same
    particle, time and step either way, the step of the analytic crossing."""
    def fall(steps_per_call):
        mat = gf.Material("glass", 2500.0)
        dom = gf.Domain((0, 0, 0), (0.01, 0.01, 0.01), (True, True, False))
        sim = gf.Simulation(dom, [mat], gf.ContactModel(gf.LinearSpringDashpot(k_n=200.0, restitution=0.5)),
                            gravity=(0, 0, -9.81), threads=2)
        sim.add_particles([[0.005, 0.005, 0.0005], [0.002, 0.002, 0.004]], 0.4e-3,
                          velocities=[[0.0, 0.0, -0.3], [0.0, 0.0, 0.0]])
        sim.steps_per_call = steps_per_call
        with pytest.raises(SimulationError) as err:
            sim.run(steps=5000)
        return sim, str(err.value)
    one, message_one = fall(1)
    many, message_many = fall(1024)
    assert message_one == message_many and "particle id 0 left the domain" in message_one
    assert one.step_count == many.step_count
    # z = 0.5 mm - 0.3 m/s t - g t^2 / 2 reaches 0 at t = 1.624 ms
    t_cross = (-0.3 + np.sqrt(0.09 + 2 * 9.81 * 0.0005)) / 9.81
    assert abs(one.step_count - t_cross / one.dt) <= 1.0


def test_ctrl_c_during_a_run_of_steps_leaves_a_consistent_state():
    """SIGINT arriving while the compiled loop runs is delivered after the commit: the state
    is the one of exactly ``step_count`` steps (bitwise), time included."""
    import os
    import signal
    import threading

    def quiet_box(steps_per_call):      # no gravity, slow: no rebuild, every step in runs
        sim = settling_box(steps_per_call, ordering=None)
        sim.system.gravity[:] = 0.0
        sim.state.v[:] *= 1e-4
        sim.fixed_dt = 2.6e-6
        return sim
    sim = quiet_box(1024)
    sim.run(steps=2)
    # compile the loop of steps before the timer is armed: on a cold cache its compilation
    # took longer than the timer, and the interrupt landed before any run of steps
    sim.run(steps=10)
    assert sim.step_count == 12
    # Python's own Ctrl-C handler, also where the test process started with SIGINT ignored
    # (a background job of a non-interactive shell)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    try:
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            sim.run(steps=300000)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    done = sim.step_count
    assert 12 < done < 300000 and sim.neighbors.rebuilds == 1
    ref = quiet_box(1)
    ref.run(steps=done)
    assert_same_run(ref, sim)


def draining_box(steps_per_call: int, watch_shift: float | None = None) -> tuple:
    """Spheres falling past a plane outlet at z = 6 mm (removed one by one as they cross),
    periodic in x and y. ``watch_shift`` [m]: register the outlet with its watch plane moved
    that far down (a wrong plane, for the twin)."""
    mat = gf.Material("glass", 2500.0)
    law = gf.LinearSpringDashpot(k_n=200.0, restitution=0.6, friction=0.4)
    dom = gf.Domain((0, 0, 0), (0.01, 0.01, 0.02), (True, True, False))
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), gravity=(0, 0, -9.81),
                        walls=[gf.PlaneWall((0, 0, 0), (0, 0, 1))], threads=2, ordering="cell",
                        adapt_workers=False)   # runs end only where the list or a plane says
    n = 300
    r = np.full(n, 0.4e-3)
    x = random_fill((0, 0, 0.008), (0.01, 0.01, 0.016), r, periodic=(True, True, False), seed=2)
    v = np.random.default_rng(6).normal(0, 0.3, (n, 3)) + (0.0, 0.0, -0.6)
    sim.add_particles(x, r, velocities=v)
    outlet = Outlet("floor", point=(0, 0, 0.006), normal=(0, 0, -1))
    if watch_shift is None:
        outlet.attach(sim)
    else:
        plane = outlet.watch_planes.copy()
        plane[0, 5] -= watch_shift
        sim.add_hook(outlet.apply, "post_step", watch_planes=plane)
    sim.steps_per_call = steps_per_call
    calls = []
    real_commit = sim._commit

    def commit(result, *args, **kw):
        calls.append(result.steps)
        real_commit(result, *args, **kw)
    sim._commit = commit
    sim.run(steps=2500)
    return sim, outlet, calls


def test_a_plane_outlet_removes_after_the_same_steps_in_runs_of_steps():
    one, outlet_one, calls_one = draining_box(1)
    many, outlet_many, calls_many = draining_box(1024)
    assert 20 < outlet_one.removed_count < 300          # removals spread over the run
    assert outlet_many.times == outlet_one.times and outlet_many.counts == outlet_one.counts
    assert_same_run(one, many)
    # rebuilds every ~12 steps (0.6 m/s) and crossings end runs too: 2,500 steps in ~550 calls
    assert max(calls_many) >= 8 and len(calls_many) < len(calls_one) / 3


def test_twin_a_watch_plane_below_the_outlet_misses_removals():
    one, outlet_one, _ = draining_box(1)
    late, outlet_late, _ = draining_box(1024, watch_shift=1e-3)
    # the removal events (what the test above compares) come later; the remaining state may
    # not show it, a sphere in free flight below the outlet touches nothing
    assert outlet_late.times[0] > outlet_one.times[0]
    assert outlet_late.times != outlet_one.times


def test_watch_planes_are_checked():
    sim = settling_box(1)
    with pytest.raises(ValueError, match="watch_planes"):
        sim.add_hook(lambda s: None, "post_step", watch_planes=[[0, 0, 2.0, 0, 0, 0]])
    with pytest.raises(ValueError, match="watch_planes"):
        sim.add_hook(lambda s: None, "pre_force", watch_planes=[[0, 0, 1.0, 0, 0, 0]])


def test_runs_in_place_then_single_steps_and_a_switch_to_heun_agree_bitwise():
    """Runs of steps write the state in place and leave the scratch springs stale: what
    follows them (single steps under an every-step hook, then the adaptive scheme) is the
    same as after one call per step. Twin: one ulp of one velocity is seen."""
    from grainflow.integrators.adaptive import AdaptiveIntegrator

    def scripted(steps_per_call, nudge=False):
        sim = settling_box(steps_per_call)
        if nudge:
            sim.state.v[7, 2] = np.nextafter(sim.state.v[7, 2], np.inf)
        sim.run(steps=400)
        hook = sim.add_hook(lambda s: None)          # every step, no trigger: single steps
        sim.run(steps=50)
        sim.hooks.remove(hook)
        sim.integrator = AdaptiveIntegrator()
        sim.run(steps=60)
        return sim
    one, many = scripted(1), scripted(1024)
    assert_same_run(one, many)
    with pytest.raises(AssertionError):
        assert_same_run(one, scripted(1024, nudge=True))


def _falling_particle(land: bool | None = None):
    """One particle falling in a large closed box, far from its walls: a run to a time needs
    no rebuild and no check, so only the landing could split it. ``land`` False makes the
    backend take runs without their landing step (the twin: the behaviour before the loop
    took it)."""
    mat = gf.Material("glass", 2500.0)
    law = gf.LinearSpringDashpot(k_n=200.0, restitution=0.6)
    sim = gf.Simulation(gf.Domain((0, 0, 0), (0.1, 0.1, 0.1)), [mat], gf.ContactModel(law),
                        gravity=(0, 0, -9.81), threads=1, ordering=None)
    sim.add_particles([[0.05, 0.05, 0.08]], 0.5e-3)
    if land is False:
        backend = sim.backend
        plain = backend.euler_steps
        backend.euler_steps = lambda *a, **kw: plain(*a, **{**kw, "land": False})
    commits = []
    real_commit = sim._commit
    sim._commit = lambda *a, **kw: (commits.append(sim.step_count), real_commit(*a, **kw))
    return sim, commits


def test_a_run_to_a_time_lands_inside_its_run_of_steps():
    """The landing step on the run's end time is taken by the compiled loop: one commit for
    the whole run, the time exactly the end, the step count that of the full steps plus the
    landing one."""
    sim, commits = _falling_particle()
    t_end = 37.3 * sim.dt
    sim.run(time=t_end)
    assert sim.time == t_end
    assert sim.step_count == 38 and len(commits) == 1


def test_twin_runs_without_the_landing_step_commit_twice():
    sim, commits = _falling_particle(land=False)
    t_end = 37.3 * sim.dt
    sim.run(time=t_end)
    assert sim.time == t_end and sim.step_count == 38
    assert len(commits) == 2


def _piston_box(steps_per_call: int):
    """Spheres settling under gravity onto a floor while a plane piston comes down from above,
    its motion starting at 1 ms: a moving plane wall inside runs of steps."""
    sim = settling_box(steps_per_call, n=200, threads=1, ordering=None)
    piston = gf.PlaneWall((0, 0, 0.02), (0, 0, -1), velocity=(0.0, 0.0, -2.0),
                          motion_start=1.0e-3, name="piston")
    sim2 = gf.Simulation(sim.domain, sim.materials, sim.contacts, gravity=(0, 0, -9.81),
                         walls=[sim.walls[0], piston], threads=1, ordering=None)
    sim2.add_particles(sim.state.x[:sim.state.n], sim.state.radius[:sim.state.n],
                       velocities=sim.state.v[:sim.state.n])
    sim2.steps_per_call = steps_per_call
    commits = []
    real_commit = sim2._commit
    sim2._commit = lambda *a, **kw: (commits.append(1), real_commit(*a, **kw))
    return sim2, piston, commits


def test_moving_plane_walls_run_in_runs_of_steps_bitwise():
    """A piston moving from its motion start on: runs of steps move its row in the compiled
    loop and give the states, springs, times and the piston's point of one call per step,
    bitwise, in far fewer calls."""
    one, p1, c1 = _piston_box(1)
    many, p2, c2 = _piston_box(1024)
    for sim in (one, many):
        sim.run(time=2.2e-3)
        sim.run(steps=300)
    assert_same_run(one, many)
    assert p1.point == p2.point and p1.point[2] < 0.02 - 2.0 * 1.0e-3
    assert one.diagnostics()["wall_contacts"] >= 1
    assert len(c1) == one.step_count and len(c2) < one.step_count / 4


def test_twin_a_run_that_leaves_the_wall_objects_behind_is_seen(monkeypatch):
    """Runs whose commit does not copy the moved rows back to the wall objects: the
    piston's point (and so every later step from Python) differs from one call per step."""
    from grainflow import simulation
    one, p1, _ = _piston_box(1)
    monkeypatch.setattr(simulation, "wall_points_from_rows", lambda system: None)
    many, p2, _ = _piston_box(1024)
    for sim in (one, many):
        sim.run(time=2.2e-3)
    assert p1.point != p2.point
