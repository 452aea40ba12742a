"""The pair-load accumulator (kernels/records.py, launchers.pair_forces): the pair pass adds
into buffers that must hold zeros, the particle pass that consumes them reads and clears the
rows of the blocks the pair pass marked, and the backend clears what an interrupted
evaluation left behind. Each check has a twin that shows it can fail."""

import numpy as np
import pytest

import grainflow as gf
from grainflow.integrators.adaptive import AdaptiveIntegrator
from grainflow.kernels.records import ACC_MAX_BLOCKS, block_shift

R = 1e-3
SPACING = 1.96 * R          # lattice neighbours overlap by 2 % of a diameter: contacts


def packed_gas(threads=2, integrator=None, cells=6):
    """A periodic lattice of touching spheres with random velocities: contacts on every
    particle, spread over both chunks and across the periodic faces."""
    p = gf.LinearSpringDashpot(k_n=1.0e3, restitution=0.9, friction=0.3)
    side = cells * SPACING
    sim = gf.Simulation(gf.Domain((0, 0, 0), (side, side, side), periodic=(True, True, True)),
                        [gf.Material("m", 2500.0)], gf.ContactModel(p, p), gravity=(0, 0, 0),
                        threads=threads, integrator=integrator)
    g = (np.arange(cells) + 0.5) * SPACING
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    v = np.random.default_rng(3).normal(0.0, 0.01, x.shape)
    sim.add_particles(x, R, velocities=v)
    return sim


def test_block_shift_gives_at_most_63_blocks_and_is_the_smallest():
    for n in (0, 1, 2, 62, 63, 64, 1000, 10**6, 10**9):
        shift = block_shift(n)
        blocks = -(-n // (1 << shift)) if n else 0
        assert blocks <= ACC_MAX_BLOCKS
        if shift > 0:      # twin: one shift less would need more than 63 blocks
            assert -(-n // (1 << (shift - 1))) > ACC_MAX_BLOCKS


@pytest.mark.parametrize("scheme", ["euler", "adaptive"])
def test_every_force_evaluation_leaves_the_accumulator_zero(scheme):
    sim = packed_gas(integrator=AdaptiveIntegrator() if scheme == "adaptive" else None)
    sim.run(steps=30)                        # Euler: steps in one call
    assert sim.diagnostics()["contacts"] > sim.state.n
    b = sim.backend
    assert not b.pair_buffer.any()
    sim.step()
    sim.compute_forces(dt=sim.dt)
    assert not b.pair_buffer.any()
    # twin: a pair pass alone leaves its loads (so the check above can see them)
    b._pair_stage(sim.system, sim.terms, sim.dt, b.kinematics(sim.system),
                  sim.neighbors.history, sim.neighbors.history_next)
    assert b.pair_buffer.any()
    assert np.count_nonzero(b.buffer_blocks) == b.threads      # both chunks marked blocks


def test_loads_left_by_an_interrupted_evaluation_are_cleared(monkeypatch):
    reference = packed_gas()
    reference.run(steps=10)
    reference.compute_forces(dt=reference.dt)
    expected = reference.state.force.copy()

    def interrupted(clear_pending: bool):
        sim = packed_gas()
        sim.run(steps=10)
        b = sim.backend
        if not clear_pending:
            monkeypatch.setattr(b, "_clear_pending_loads", lambda: None)
        # a pair pass whose particle pass never ran (Ctrl-C, a mesh overflow)
        b._pair_stage(sim.system, sim.terms, sim.dt, b.kinematics(sim.system),
                      sim.neighbors.history, sim.neighbors.history_next)
        sim.compute_forces(dt=sim.dt)
        return sim.state.force

    np.testing.assert_array_equal(interrupted(clear_pending=True), expected)
    # twin: without the clearing the stale loads are counted twice
    doubled = interrupted(clear_pending=False)
    assert np.abs(doubled - expected).max() > 0.5 * np.abs(expected).max()


def test_an_interrupted_pass_clears_only_the_accumulator_it_was_adding_into():
    """The backend remembers which accumulator a started pass adds into (the pair buffers, or
    the gathered multirate sub-steps' own) and zeroes that one, and only that one, before the
    next pass. Twin: a pass declared consumed leaves both as they are."""
    from grainflow.backends.cpu.backend import CpuBackend
    b = CpuBackend(threads=2, adapt_workers=False)
    b._set_pair_buffer(10)

    def soil():
        b.pair_buffer[...] = 1.0
        b.buffer_blocks[...] = 1
        b._cluster_scratch._acc = (np.ones((2, 5, 6)), np.ones(2, dtype=np.int64),
                                   np.array([block_shift(5)], dtype=np.int64))

    soil()
    b._mark_pending("clusters")
    b._clear_pending_loads()
    assert not b._cluster_scratch._acc[0].any() and not b._cluster_scratch._acc[1].any()
    assert b.pair_buffer.all() and b.buffer_blocks.all()
    soil()
    b._mark_pending("pairs")
    b._mark_pending("pairs")                 # the next pass clears what the first left
    assert not b.pair_buffer.any() and not b.buffer_blocks.any()
    assert b._cluster_scratch._acc[0].all()
    b._particle_stage_done()
    soil()                                   # twin: consumed loads are not touched
    b._mark_pending("clusters")
    b._particle_stage_done()
    b._clear_pending_loads()
    assert b.pair_buffer.all() and b._cluster_scratch._acc[0].all()
