"""Checkpoint/restart (grainflow.io.checkpoint): bitwise continuation and file validation.

The set-up is frictional (mu = 0.3, so the tangential springs carry state), polydisperse,
periodic in x and y with plane walls in z and gravity; speeds are high enough that the
neighbour list is rebuilt several times in each half of the run.
"""

import h5py
import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.io import checkpoint as ck
from grainflow.io.checkpoint import CheckpointError, CheckpointWarning, restore_checkpoint, \
    write_checkpoint

L = 0.008          # [m]
N_PART = 300
N_STEPS = 200


def build(threads=2, n=N_PART, material="glass", walls_axes=(2,), add=True):
    mat = gf.Material(material, 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=1e4, restitution=0.9, friction=0.3))
    dom = gf.Domain((0, 0, 0), (L, L, L), (True, True, False))
    walls = gf.box_walls((0, 0, 0), (L, L, L), axes=walls_axes)
    sim = gf.Simulation(dom, [mat], cm, gravity=(0, 0, -9.81), walls=walls, threads=threads)
    if add:
        r = np.random.default_rng(0).uniform(0.4e-3, 0.6e-3, n)
        x = random_fill((0, 0, 0), (L, L, L), r, periodic=(True, True, False), seed=1)
        sim.add_particles(x, r, velocities=gaussian_velocities(n, 2.0, seed=2))
    return sim


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """(uninterrupted 2N-step run, run stopped after N steps, its checkpoint path)."""
    tmp = tmp_path_factory.mktemp("restart")
    a = build()
    a.run(steps=2 * N_STEPS)
    b = build()
    b.run(steps=N_STEPS)
    path = f"{tmp}/ck.h5"
    write_checkpoint(path, b, case_text="# case\nname = 'restart test'\n")
    return a, b, path


def _restored(path, **kw):
    c = build(add=False, **kw)
    restore_checkpoint(path, c)
    return c


def test_bitwise_restart(reference):
    a, b, path = reference
    # the checkpoint carries live springs and the second half rebuilds the list
    assert np.count_nonzero(b.neighbors.history[:, 0]) > 10
    assert np.count_nonzero(b.state.wall_history) > 0
    assert a.neighbors.rebuilds > b.neighbors.rebuilds + 2
    c = _restored(path)
    assert c.neighbors.rebuilds == b.neighbors.rebuilds
    c.step()
    assert c.neighbors.rebuilds == build_and_step_rebuilds(b)
    c.run(steps=N_STEPS - 1)
    for name in ("x", "v", "omega", "wall_history", "id", "radius"):
        assert np.array_equal(a.state.arrays[name], c.state.arrays[name]), name
    nl_a, nl_c = a.neighbors, c.neighbors
    assert np.array_equal(nl_a.count, nl_c.count)
    assert np.array_equal(nl_a.partners, nl_c.partners)
    assert np.array_equal(nl_a.history, nl_c.history)
    assert (a.time, a.step_count, a.force_evaluations, nl_a.rebuilds) == \
        (c.time, c.step_count, c.force_evaluations, nl_c.rebuilds)
    assert a.diagnostics() == c.diagnostics()


def build_and_step_rebuilds(b):
    """Rebuild count after one more step of a copy of b's run (rebuilt from scratch)."""
    d = build()
    d.run(steps=N_STEPS + 1)
    return d.neighbors.rebuilds


def test_perturbed_restart_differs(reference):
    """Twin of the bitwise test: a tiny change in the restored state must show."""
    a, _, path = reference
    c = _restored(path)
    c.state.v[0, 0] *= 1.0 + 1e-9
    c.run(steps=N_STEPS)
    assert not np.array_equal(a.state.v, c.state.v)


def test_restores_counters_rng_walls_and_case(reference):
    _, b, path = reference
    b.rng.random(3)                      # advance b's generator: the checkpoint holds the old
    c = _restored(path)
    assert c.state.n == b.state.n and c.state.next_id == b.state.next_id
    assert c._dt_cache == b._dt_cache and c._last_dt == b._last_dt and c.fixed_dt is None
    assert np.array_equal(c._last_stats, b._last_stats)
    assert [w.point for w in c.walls] == [w.point for w in b.walls]
    assert np.array_equal(c.wall_rows, b.wall_rows)
    assert ck.read_case_text(path) == "# case\nname = 'restart test'\n"
    d = build(add=False)
    d.rng.random(5)
    restore_checkpoint(path, d)
    assert np.array_equal(d.rng.random(4), c.rng.random(4))


def test_moving_wall_position_restored(tmp_path):
    def mk():
        s = build(add=False)
        s.walls[1].velocity = (0.0, 0.0, -0.01)
        return s
    s = mk()
    s.add_particles([[L / 2, L / 2, L / 2]], 0.5e-3)
    s.run(steps=20)
    write_checkpoint(tmp_path / "w.h5", s)
    c = mk()
    restore_checkpoint(tmp_path / "w.h5", c)
    assert c.walls[1].point == s.walls[1].point != (L, L, L)
    assert np.array_equal(c.wall_rows, s.wall_rows)


def test_thread_count_mismatch_warns(reference):
    _, b, path = reference
    with pytest.warns(CheckpointWarning, match="threads"):
        c = _restored(path, threads=1)
    assert c.neighbors.chunk_bounds.shape == (2,)
    c.run(steps=5)                      # still runs (chunks re-cut for one thread)
    assert np.isfinite(c.state.x).all()


def _expect_error(path, match):
    c = build(add=False)
    with pytest.raises(CheckpointError, match=match):
        restore_checkpoint(path, c)
    assert c.state.n == 0 and c.time == 0.0     # nothing was changed


def test_missing_and_random_file(tmp_path):
    _expect_error(tmp_path / "nope.h5", "does not exist")
    p = tmp_path / "random.h5"
    p.write_bytes(np.random.default_rng(0).bytes(4096))
    _expect_error(p, "not an HDF5 file")


@pytest.mark.parametrize("keep", [0.5, 0.9, -64])
def test_truncated_file(reference, tmp_path, keep):
    _, _, path = reference
    data = open(path, "rb").read()
    cut = int(len(data) * keep) if keep > 0 else len(data) + keep
    p = tmp_path / "trunc.h5"
    p.write_bytes(data[:cut])
    _expect_error(p, "trunc|corrupt")


def test_corrupted_payload(reference, tmp_path):
    """Flip bytes inside the particle positions: the Fletcher-32 checksum catches it."""
    _, _, path = reference
    with h5py.File(path, "r") as f:
        off = f["particles/x"].id.get_chunk_info(0).byte_offset   # chunked (checksummed)
    data = bytearray(open(path, "rb").read())
    for k in range(off + 100, off + 108):
        data[k] ^= 0xFF
    p = tmp_path / "flip.h5"
    p.write_bytes(bytes(data))
    _expect_error(p, "corrupt")


def _copy(path, tmp_path, edit):
    p = tmp_path / "edit.h5"
    p.write_bytes(open(path, "rb").read())
    with h5py.File(p, "r+") as f:
        edit(f)
    return p


def test_version_and_missing_data(reference, tmp_path):
    _, _, path = reference
    _expect_error(_copy(path, tmp_path, lambda f: f.attrs.__setitem__("format_version", 99)),
                  "format version 99")
    _expect_error(_copy(path, tmp_path,
                        lambda f: f.attrs.__setitem__("grainflow_version", "9.7.0")),
                  "grainflow 9.7.0")
    _expect_error(_copy(path, tmp_path, lambda f: f.__delitem__("neighbors/history")),
                  "neighbors/history")
    _expect_error(_copy(path, tmp_path, lambda f: f.__delitem__("particles/v")),
                  "particles/v")


def test_mismatched_simulation(reference):
    _, _, path = reference
    c = build(add=False, material="steel")
    with pytest.raises(CheckpointError, match="materials"):
        restore_checkpoint(path, c)
    c = build(add=False, walls_axes=(0, 2))
    with pytest.raises(CheckpointError, match="walls"):
        restore_checkpoint(path, c)


def test_killed_write_keeps_previous_checkpoint(reference, tmp_path, monkeypatch):
    _, b, ref_path = reference
    path = tmp_path / "ck.h5"
    write_checkpoint(path, b)
    s = build()
    s.run(steps=10)
    real_put = ck._put
    calls = {"n": 0}

    def dying_put(group, name, data):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt("killed while writing")
        real_put(group, name, data)

    monkeypatch.setattr(ck, "_put", dying_put)
    with pytest.raises(KeyboardInterrupt):
        write_checkpoint(path, s)
    monkeypatch.undo()
    assert not (tmp_path / "ck.h5.tmp").exists()
    c = _restored(path)
    assert c.step_count == b.step_count
    assert np.array_equal(c.state.x, b.state.x)
    # a hard kill leaves the .tmp file behind; it must not be taken for the checkpoint
    (tmp_path / "ck.h5.tmp").write_bytes(b"partial")
    c = _restored(path)
    assert c.step_count == b.step_count
    write_checkpoint(path, s)             # and the next write replaces both
    assert not (tmp_path / "ck.h5.tmp").exists()
    assert _restored(path).step_count == s.step_count


# -- the adaptive integrator continues bitwise too ------------------------------------------------
def _adaptive(sim):
    from grainflow.integrators.adaptive import AdaptiveIntegrator
    sim.integrator = AdaptiveIntegrator(tol=1e-3)
    return sim


def test_adaptive_bitwise_restart(tmp_path):
    steps = 120
    a = _adaptive(build())
    a.run(steps=2 * steps)
    b = _adaptive(build())
    b.run(steps=steps)
    assert b.integrator.rejected > 0 and b.integrator.accepted == steps   # dt varied
    path = tmp_path / "ad.h5"
    write_checkpoint(path, b)
    with h5py.File(path, "r") as f:
        assert "integrator" in f and f["integrator/h_prev"].shape == b.neighbors.history.shape
    c = _adaptive(build(add=False))            # as the case loader: integrator before particles
    restore_checkpoint(path, c)
    assert c.integrator.dt == b.integrator.dt
    c.run(steps=steps)
    for name in ("x", "v", "omega", "wall_history"):
        assert np.array_equal(a.state.arrays[name], c.state.arrays[name]), name
    assert (a.time, a.step_count, a.force_evaluations) == (c.time, c.step_count,
                                                           c.force_evaluations)
    assert a.integrator.diagnostics() == c.integrator.diagnostics()


def test_adaptive_restart_without_integrator_state_differs(tmp_path):
    """Twin: dropping the integrator group (start afresh: a^n recomputed, dt = sim.dt, spring
    rate unknown) must break the bitwise continuation that the test above checks."""
    steps = 120
    a = _adaptive(build())
    a.run(steps=2 * steps)
    b = _adaptive(build())
    b.run(steps=steps)
    path = tmp_path / "ad.h5"
    write_checkpoint(path, b)
    with h5py.File(path, "r+") as f:
        del f["integrator"]
    c = _adaptive(build(add=False))
    restore_checkpoint(path, c)
    assert c.integrator.dt is None
    c.run(steps=steps)
    assert not np.array_equal(a.state.x, c.state.x)


def test_adaptive_checkpoint_with_wrong_integrator_arrays_is_refused(tmp_path):
    b = _adaptive(build())
    b.run(steps=20)
    path = tmp_path / "ad.h5"
    write_checkpoint(path, b)
    with h5py.File(path, "r+") as f:
        del f["integrator/wh_prev"]
        f["integrator"].create_dataset("wh_prev", data=np.zeros((3, 3)))
    c = _adaptive(build(add=False))
    with pytest.raises(CheckpointError, match="wh_prev"):
        restore_checkpoint(path, c)
    assert c.state.n == 0                     # nothing changed


def test_padded_rows_of_an_older_checkpoint_load_packed(reference):
    # checkpoints written before the packed layout hold padded rows (capacity slots per
    # particle, undefined past count): loading packs the listed slots and drops the rest
    from grainflow.neighbors.verlet import NeighborList
    _, b, _ = reference
    nl = b.neighbors
    d = nl.state_dict()
    n, cap = nl.count.shape[0], nl.capacity
    used = np.arange(cap)[None, :] < nl.count[:, None]
    padded = dict(d)
    padded["partners"] = np.full((n, cap), 12345, np.int32)
    padded["images"] = np.full((n, cap), 13, np.int8)
    padded["history"] = np.full((n, cap, 3), 7.0)
    padded["partners"][used], padded["images"][used] = d["partners"], d["images"]
    padded["history"][used] = d["history"]
    fresh = NeighborList(nl.skin)
    assert fresh.check_state_dict(padded, n) is None
    fresh.load_state_dict(padded, b.domain.length)
    for name in ("start", "count", "partners", "images", "history"):
        assert np.array_equal(getattr(fresh, name), getattr(nl, name)), name
    # twin: a padded row whose count exceeds its capacity is refused
    bad = dict(padded)
    bad["count"] = nl.count.copy()
    bad["count"][0] = cap + 1
    assert fresh.check_state_dict(bad, n) is not None
