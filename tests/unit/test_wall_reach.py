"""The walls' reach masks (``forces.walls.walls_within_reach``): a particle looks only at the
walls it can touch before the next rebuild, and the run is bitwise the one that looks at every
wall for every particle."""

import numpy as np
import pytest

import grainflow as gf
from grainflow.backends.cpu import backend as cpu_backend
from grainflow.forces import walls as walls_module
from grainflow.geometry.fill import random_fill
from grainflow.geometry.walls import RevolvedWall

FIELDS = ("x", "v", "omega", "force", "torque", "wall_history")


def silo(n: int = 300) -> gf.Simulation:
    """Frictional spheres falling into a cylinder (a surface of revolution) on a plane
    floor, with a slanted plane inside: wall contacts start, slide and end during the run."""
    mat = gf.Material("glass", 2500.0)
    law = gf.LinearSpringDashpot(k_n=300.0, restitution=0.5, friction=0.5, rolling_friction=0.02)
    dom = gf.Domain((-0.007, -0.007, 0.0), (0.007, 0.007, 0.03), (False, False, False))
    walls = [RevolvedWall.cylinder((0, 0, 0), (0, 0, 1), 0.006, 0.03),
             gf.PlaneWall((0, 0, 0), (0, 0, 1)),
             gf.PlaneWall((0, 0, 0.0002), (0.1, 0.0, 0.995)),
             gf.PlaneWall((0, 0, 0.03), (0, 0, -1))]
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), gravity=(0, 0, -9.81), walls=walls,
                        threads=2)
    r = np.full(n, 0.4e-3)
    x = random_fill((-0.0039, -0.0039, 0.0015), (0.0039, 0.0039, 0.012), r, seed=3)
    sim.add_particles(x, r, velocities=np.random.default_rng(2).normal(0, 0.3, (n, 3)))
    return sim


def every_wall(n, x_ref, radius, rows, travel, hist_a, hist_b, all_walls, out):
    out[:] = -1                       # the reference: every wall for every particle


def run(sim: gf.Simulation, steps: int = 3000) -> gf.Simulation:
    sim.wall_contacts_seen = 0

    def count(s):
        s.wall_contacts_seen += s.diagnostics()["wall_contacts"]
    sim.add_hook(count, every_steps=50)
    sim.run(steps=steps)
    return sim


def assert_same(a, b):
    for name in FIELDS:
        np.testing.assert_array_equal(a.state.arrays[name], b.state.arrays[name], err_msg=name)
    assert a.diagnostics()["wall_contacts"] == b.diagnostics()["wall_contacts"]


def test_masked_walls_give_the_run_of_every_wall_bitwise(monkeypatch):
    masked = run(silo())
    monkeypatch.setattr(cpu_backend, "walls_within_reach", every_wall)
    full = run(silo())
    assert_same(masked, full)
    assert masked.wall_contacts_seen == full.wall_contacts_seen
    assert masked.neighbors.rebuilds > 10 and masked.wall_contacts_seen > 50
    reach = masked.system.wall_reach
    assert (reach == 0).mean() > 0.3            # most particles skip every wall
    assert np.all(reach >= 0)


def test_twin_a_mask_without_the_skin_allowance_changes_the_run(monkeypatch):
    """Masks that forget the motion before the next rebuild (travel 0) miss contacts that
    start between rebuilds: the comparison above sees it."""
    real = walls_module.walls_within_reach

    def no_travel(n, x_ref, radius, rows, travel, hist_a, hist_b, all_walls, out):
        real(n, x_ref, radius, rows, 0.0, hist_a, hist_b, all_walls, out)
    masked = run(silo())
    monkeypatch.setattr(cpu_backend, "walls_within_reach", no_travel)
    wrong = run(silo())
    with pytest.raises(AssertionError):
        assert_same(masked, wrong)


def three_at_rest() -> gf.Simulation:
    """Three spheres of the silo at rest: far from every wall, at the cylinder, near the
    axis; forces evaluated once."""
    sim = silo(n=3)
    st = sim.state
    st.x[:] = [[0.0, 0.0, 0.02], [0.0058, 0.0, 0.02], [0.002, 0.002, 0.02]]
    st.v[:] = 0.0
    sim.neighbors.invalidate()
    sim.compute_forces()
    return sim


def test_mask_bits_near_far_spring_and_moving():
    sim = three_at_rest()
    sim.state.arrays["wall_history"][2, 3] = (1e-7, 0.0, 0.0)   # an old spring on the lid
    sim.neighbors.invalidate()
    sim.compute_forces()
    reach = sim.system.wall_reach
    assert reach[0] == 0                                   # far from every wall
    assert reach[1] == 1                                   # at the cylinder only
    assert reach[2] == 1 << 3                              # its spring keeps the lid
    sim.system.walls_moving = True
    sim.compute_forces()
    assert np.all(sim.system.wall_reach == -1)


def _stale_scratch(monkeypatch=None, keep_scratch=False):
    """Three spheres of the silo, particle 0 far from every wall; a stale spring on the lid
    is left in the backend's scratch buffer for it before the mask is recomputed. Returns
    (its mask, its committed lid spring after the evaluation's commit)."""
    if keep_scratch:
        # the twin: the mask rule without the scratch's zeros (the bits from the committed
        # springs and the geometry only)
        def no_zeros(n, x_ref, radius, rows, travel, hist_a, hist_b, all_walls, out):
            walls_module.walls_within_reach(n, x_ref, radius, rows, travel, hist_a,
                                            hist_b.copy(), all_walls, out)
        monkeypatch.setattr(cpu_backend, "walls_within_reach", no_zeros)
    sim = three_at_rest()
    sim.backend.wall_history_next[0, 3] = (1e-7, 0.0, 0.0)
    sim.neighbors.invalidate()
    sim.compute_forces()
    sim.backend.commit_springs(sim.system)
    return int(sim.system.wall_reach[0]), sim.state.arrays["wall_history"][0, 3].copy()


def test_a_stale_scratch_spring_neither_sets_a_bit_nor_becomes_current():
    # the mask depends on the state alone (a multirate scheme's marking reads it)
    mask, spring = _stale_scratch()
    assert mask == 0 and np.all(spring == 0.0)


def test_twin_a_stale_scratch_spring_left_in_place_becomes_current(monkeypatch):
    mask, spring = _stale_scratch(monkeypatch, keep_scratch=True)
    assert mask == 0 and spring[0] == 1e-7
