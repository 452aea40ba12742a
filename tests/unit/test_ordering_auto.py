"""``auto`` ordering (issue 5): the trial score and the choice it makes through timing noise.

The step times are injected through the Reorderer's clock, so the tests decide which candidate
is fastest and how noisy the machine is; the simulation itself runs for real (its rebuilds
delimit the trial windows)."""

import numpy as np
import pytest

from grainflow.geometry.domain import Domain
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.materials import ContactModel, LinearSpringDashpot, Material
from grainflow.ordering import ReorderPolicy, install
from grainflow.ordering.auto import trial_score
from grainflow.simulation import Simulation

REBUILD_EXTRA = 3.0          # a rebuild step costs this much more than a plain one [ms]


def test_trial_score_is_the_median_step_plus_amortised_rebuild_and_reorder():
    t = np.array([1.0, 1.1, 0.9, 1.0, 30.0, 1.0, 4.0])      # one spike, one rebuild step
    rebuilt = np.array([False] * 6 + [True])
    # median plain step 1.0; rebuild excess 3.0 over 10 steps; reorder 5.0 over 100 steps
    assert trial_score(t, rebuilt, 10.0, 5.0, 100.0) == pytest.approx(1.0 + 0.3 + 0.05)
    assert trial_score(np.array([]), np.array([], bool), 10.0, 0.0, 1.0) == float("inf")


def _gas(n=300, seed=2):
    r = np.full(n, 0.5e-3)
    length = (np.sum(4 / 3 * np.pi * r ** 3) / 0.2) ** (1 / 3)
    x = random_fill((0.0,) * 3, (length,) * 3, r, periodic=(True,) * 3, seed=seed)
    sim = Simulation(Domain((0.0,) * 3, (length,) * 3, (True,) * 3),
                     [Material("glass", 2500.0)],
                     ContactModel(LinearSpringDashpot(k_n=2.0e3, restitution=0.9)),
                     tcoll_ratio=50.0)
    sim.add_particles(x, r, velocities=gaussian_velocities(n, 0.5, seed=seed + 1))
    return sim


class NoisyMachine:
    """A clock [s] advanced after every step by the cost [ms] of the ordering in use: a
    per-method base cost, log-normal jitter of ``jitter`` (the machine here: 7-9 % median
    absolute deviation at N = 1e5), spikes of +100 % on 5 % of the steps (another process took
    the core), a drift of +-``drift`` with a period of ``period`` steps and a random phase, and
    REBUILD_EXTRA on rebuild steps."""

    def __init__(self, base_ms: dict, seed: int, jitter=0.1, drift=0.1, period=1000.0):
        self.base = base_ms
        self.rng = np.random.default_rng(seed)
        self.jitter, self.drift, self.period = jitter, drift, period
        self.phase = self.rng.uniform(0.0, 2 * np.pi)
        self.t = 0.0
        self.k = 0
        self.reorderer = None
        self.rebuilds = 0

    def __call__(self) -> float:
        return self.t

    def advance(self, sim) -> None:
        cost = self.base[self.reorderer.method] * np.exp(self.rng.normal(0.0, self.jitter))
        cost *= 1.0 + self.drift * np.sin(2 * np.pi * self.k / self.period + self.phase)
        if self.rng.random() < 0.05:
            cost *= 2.0
        if sim.neighbors.rebuilds > self.rebuilds:
            cost += REBUILD_EXTRA
        self.rebuilds = sim.neighbors.rebuilds
        self.k += 1
        self.t += 1e-3 * cost


def _race(base_ms: dict, seed: int, when: str = "before_rebuild", **noise) -> dict:
    """auto's first decision on a gas timed by a NoisyMachine."""
    sim = _gas()
    machine = NoisyMachine(base_ms, seed, **noise)
    sim.add_hook(machine.advance, stage="post_step")        # runs before the reorderer's hook
    r = install(sim, ReorderPolicy("auto", every_rebuilds=10, when=when), clock=machine)
    machine.reorderer = r
    while not r.choices and sim.step_count < 5000:
        sim.run(steps=50)
    assert r.choices, "auto made no choice"
    return r.choices[0]


# the fastest candidate is 5 % faster than the next one: more than auto's 3 % margin
FAST_KDTREE = {"cell": 1.00, "morton": 1.05, "morton-kdtree": 0.95}
FAST_CELL = {"cell": 0.95, "morton": 1.00, "morton-kdtree": 1.05}


@pytest.mark.parametrize("seed", range(4))
def test_auto_finds_the_fastest_candidate_through_noise(seed):
    assert _race(FAST_KDTREE, seed)["method"] == "morton-kdtree"


def test_auto_after_rebuild_timing_finds_the_fastest_candidate():
    assert _race(FAST_KDTREE, 11, when="after_rebuild")["method"] == "morton-kdtree"


@pytest.mark.parametrize("seed", range(2))
def test_twin_another_fastest_candidate_is_found_instead(seed):
    # must-fail twin of the test above: the same machine with cell fastest gives cell
    assert _race(FAST_CELL, seed)["method"] == "cell"


def test_race_length_adapts_to_the_noise():
    quiet = _race(FAST_KDTREE, 3, jitter=0.01, drift=0.0)
    assert quiet["resolved"] and quiet["rounds"] == 2 and quiet["method"] == "morton-kdtree"
    # a fast drift (+-15 % over 300 steps, about 8 windows) needs more rounds to settle
    noisy = _race(FAST_KDTREE, 3, jitter=0.1, drift=0.15, period=300.0)
    assert noisy["rounds"] > quiet["rounds"]


def test_equal_candidates_end_the_race_as_soon_as_the_margin_is_established():
    same = {"cell": 1.0, "morton": 1.0, "morton-kdtree": 1.0}
    d = _race(same, 5, jitter=0.02, drift=0.0)
    assert d["resolved"] and d["rounds"] == 2
