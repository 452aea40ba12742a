"""The CPU backend's worker chooser: it keeps the faster worker count on simulated step times,
follows a change of load, and results do not depend on the worker count (bitwise)."""

import numpy as np

import grainflow as gf
from grainflow.backends.cpu.workers import WorkerChooser


def drive(chooser, step_time, steps, rng):
    """Feed ``steps`` step times (step_time(workers) with 10 % jitter and rare 3x spikes)."""
    used = []
    for _ in range(steps):
        t = step_time(chooser.current) * rng.uniform(0.9, 1.1)
        if rng.random() < 0.03:
            t *= 3.0
        chooser.record(t)
        used.append(chooser.current)
    return np.array(used)


def test_a_small_gain_is_not_worth_a_switch():
    """One worker 10 % faster (noise-level on a shared machine): the default stays."""
    rng = np.random.default_rng(4)
    ch = WorkerChooser(2)
    used = drive(ch, lambda w: 1.0 if w == 1 else 1.1, 20000, rng)
    assert (used == 2).mean() > 0.97


def test_keeps_all_workers_when_they_are_faster():
    rng = np.random.default_rng(0)
    ch = WorkerChooser(2)
    used = drive(ch, lambda w: 1.0 if w == 2 else 1.8, 20000, rng)
    assert (used == 2).mean() > 0.97 and ch.switches == 0


def test_switches_to_one_worker_under_load_and_back():
    rng = np.random.default_rng(1)
    ch = WorkerChooser(2)
    loaded = lambda w: 1.0 if w == 1 else 20.0           # two-thread regions stall
    used = drive(ch, loaded, 6000, rng)
    assert (used[-3000:] == 1).mean() > 0.97
    idle = lambda w: 1.0 if w == 2 else 1.8               # load gone: back to two
    used = drive(ch, idle, 20000, rng)
    assert (used[-10000:] == 2).mean() > 0.97 and ch.switches >= 2


def test_a_stalled_default_costs_few_steps():
    """Two workers stalling at 20x a one-worker step (two busy loops on two cores): a decisive
    probe and losing probes cut after ``probe_first`` steps keep the steps at the stalled
    setting to the first window plus a few per probe. Twin: without the
    decisive switch and the early cut (the chooser before issue 12's tenth session) the same
    load costs more than twice as many."""
    def stalled_steps(**options):
        rng = np.random.default_rng(5)
        ch = WorkerChooser(2, **options)
        used = drive(ch, lambda w: 1.0 if w == 1 else 20.0, 6000, rng)
        return int((used == 2).sum()), ch
    n, ch = stalled_steps()
    # the first window (32), then losing probes of 1 + 3 steps (log2(256 / 8) + 1 = 6 of
    # them at most within 6000 steps)
    assert n <= 32 + 4 * 6, n
    assert ch.current == 1 and ch.switches == 1
    old, _ = stalled_steps(decisive=0.0, probe_first=12, abort=1e9)
    assert old > 1.5 * n, (old, n)


def test_twin_a_margin_of_half_keeps_the_slower_default():
    """With a 50 % margin a candidate 44 % faster is not taken: the margin is what decides."""
    rng = np.random.default_rng(2)
    ch = WorkerChooser(2, margin=0.5)
    used = drive(ch, lambda w: 1.0 if w == 1 else 1.8, 6000, rng)
    assert (used[-3000:] == 2).mean() > 0.9


def _gas(adapt):
    p = gf.LinearSpringDashpot(k_n=1e3, restitution=0.9, friction=0.3)
    sim = gf.Simulation(gf.Domain((0, 0, 0), (0.02,) * 3, (True,) * 3), [gf.Material("g", 2500.0)],
                        gf.ContactModel(p), threads=2, adapt_workers=adapt)
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(*[np.arange(8)] * 3), -1).reshape(-1, 3) * 2.4e-3 + 1.2e-3
    sim.add_particles(g, 1e-3, velocities=rng.normal(0, 0.5, g.shape))
    return sim


def test_results_do_not_depend_on_the_worker_count():
    import numba
    a, b = _gas(False), _gas(False)
    a.run(steps=150)
    seen = set()
    for k in range(150):                  # b alternates between one and two workers
        b.backend.workers = 1 + k % 2
        b.step()
        seen.add(numba.get_num_threads())
    assert seen == {1, 2}
    assert np.array_equal(a.state.x, b.state.x) and np.array_equal(a.state.v, b.state.v)
    assert a.diagnostics()["contacts"] > 0
    c = _gas(False)                       # twin: one step 1e-12 longer is seen bitwise
    c.step(c.dt * (1.0 + 1e-12))
    c.run(steps=149)
    assert not np.array_equal(a.state.x, c.state.x)


def test_a_run_of_steps_reported_at_once_decides_as_the_steps_one_by_one():
    """Steps taken in one call report their mean time k times (``record(t, k)``, k at most
    ``steps_to_decision()``, as the Simulation asks): the same decisions as k single records."""
    rng = np.random.default_rng(7)
    single, runs = WorkerChooser(2), WorkerChooser(2)
    step_time = lambda w: 1.0 if w == 1 else 5.0          # one worker is much faster
    used_single, used_runs = [], []
    for _ in range(400):
        k = min(int(rng.integers(1, 40)), runs.steps_to_decision())
        t = step_time(runs.current) * rng.uniform(0.9, 1.1)
        assert single.current == runs.current and single.steps_to_decision() >= k
        for _ in range(k):
            single.record(t)
        runs.record(t, k)
        used_single.append(single.current)
        used_runs.append(runs.current)
    assert used_single == used_runs and runs.switches == 1 and runs.current == 1
    assert runs.probes == single.probes > 3
