"""Neighbour list against brute force, and contact history under permutation (issue 2, validation 6)."""

import numpy as np
from hypothesis import given, settings, strategies as st

import grainflow as gf
from grainflow.geometry.fill import random_fill
from grainflow.neighbors.verlet import NeighborList


def _box_arrays(length, periodic):
    """lo, length and periodicity as a Domain gives them to the list (read-only arrays), so
    the build compiled for the runs is the one tested (one specialisation fewer to compile)."""
    d = gf.Domain((0.0, 0.0, 0.0), tuple(float(v) for v in length),
                  tuple(bool(p) for p in periodic))
    return d.lo_array, d.length, d.periodic_array


def brute_force_pairs(x, r, skin, length, periodic):
    d = x[None, :, :] - x[:, None, :]
    for a in range(3):
        if periodic[a]:
            d[..., a] -= length[a] * np.floor(d[..., a] / length[a] + 0.5)
    dist = np.sqrt((d ** 2).sum(-1))
    cut = r[:, None] + r[None, :] + skin
    i, j = np.nonzero(np.triu(dist < cut, k=1))
    return {(int(a), int(b)) for a, b in zip(i, j)}


def listed_pairs(nl):
    return {(int(min(a, b)), int(max(a, b))) for a, b in nl.pairs()}


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 300), seed=st.integers(0, 10_000),
       periodic=st.tuples(st.booleans(), st.booleans(), st.booleans()),
       size_ratio=st.floats(1.0, 3.0), skin_frac=st.floats(0.01, 0.5),
       shuffle=st.booleans())
def test_neighbor_list_equals_brute_force(n, seed, periodic, size_ratio, skin_frac, shuffle):
    rng = np.random.default_rng(seed)
    rmin = 0.5e-3
    r = rng.uniform(rmin, rmin * size_ratio, n)
    length = np.full(3, max(12 * rmin * size_ratio, (np.sum(r ** 3) * 40) ** (1 / 3)))
    x = rng.uniform(0, 1, (n, 3)) * length       # overlaps allowed: the list does not care
    if shuffle:
        x = x[rng.permutation(n)]
    skin = skin_frac * 2 * rmin
    nl = NeighborList(skin)
    nl.build(x, r, np.arange(n, dtype=np.int64), *_box_arrays(length, periodic), 2)
    assert listed_pairs(nl) == brute_force_pairs(x, r, skin, length, periodic)
    assert nl.count.max(initial=0) <= nl.capacity


def test_capacity_grows_on_overflow_without_losing_pairs():
    rng = np.random.default_rng(1)
    n = 400
    length = np.full(3, 6e-3)
    x = rng.uniform(0, 1, (n, 3)) * length     # dense: many neighbours per particle
    r = np.full(n, 0.5e-3)
    nl = NeighborList(0.2e-3, capacity=2)
    nl.build(x, r, np.arange(n, dtype=np.int64), np.zeros(3), length, np.ones(3, bool), 1)
    assert nl.overflows >= 1 and nl.capacity >= nl.count.max()
    assert listed_pairs(nl) == brute_force_pairs(x, r, 0.2e-3, length, [True] * 3)


def sheared_bed(seed=0):
    """A frictional polydisperse periodic gas with many lasting contacts."""
    n = 300
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.4e-3, 0.6e-3, n)
    length = (np.sum(4 / 3 * np.pi * r ** 3) / 0.3) ** (1 / 3)
    params = gf.LinearSpringDashpot(k_n=1e4, restitution=0.9, friction=0.3)
    sim = gf.Simulation(gf.Domain((0, 0, 0), (length,) * 3, (True,) * 3),
                        [gf.Material("g", 2500.0)], gf.ContactModel(params), threads=1)
    x = random_fill((0, 0, 0), (length,) * 3, r, periodic=(True,) * 3, seed=seed)
    sim.add_particles(x, r, velocities=rng.normal(0, 0.5, (n, 3)))
    sim.run(steps=300)
    return sim


def springs_by_pair(sim):
    """{(id_a, id_b): spring seen from id_a} for every listed pair with a non-zero spring."""
    nl, ids = sim.neighbors, sim.state.id
    out = {}
    for i in range(sim.state.n):
        for s in range(nl.start[i], nl.start[i + 1]):
            h = nl.history[s]
            if np.any(h != 0):
                a, b = int(ids[i]), int(ids[nl.partners[s]])
                out[(a, b)] = h.copy()
                out[(b, a)] = -h
    return out


def test_history_follows_the_pair_through_a_random_permutation():
    sim = sheared_bed()
    before = springs_by_pair(sim)
    assert len(before) > 20
    perm = np.random.default_rng(5).permutation(sim.state.n)
    sim.permute(perm)
    sim.neighbors.invalidate()
    sim.ensure_neighbors()        # rebuild: history carried over by persistent id
    after = springs_by_pair(sim)
    assert before.keys() == after.keys()
    for key, h in before.items():
        assert np.array_equal(after[key], h), key


def pairs_by_id(sim):
    ids = sim.state.id
    return {tuple(sorted((int(ids[a]), int(ids[b])))) for a, b in sim.neighbors.pairs()}


def test_permute_renumbers_a_valid_list_without_rebuild():
    sim = sheared_bed()
    before, pairs_before = springs_by_pair(sim), pairs_by_id(sim)
    rebuilds, x_ref = sim.neighbors.rebuilds, sim.neighbors.x_ref.copy()
    ids = sim.state.id.copy()
    perm = np.random.default_rng(5).permutation(sim.state.n)
    sim.permute(perm)
    nl = sim.neighbors
    assert nl.valid and nl.rebuilds == rebuilds
    assert np.array_equal(nl.x_ref, x_ref[perm]) and np.array_equal(nl.ids_at_build, ids[perm])
    assert pairs_by_id(sim) == pairs_before
    after = springs_by_pair(sim)
    assert after.keys() == before.keys()
    assert all(np.array_equal(after[k], h) for k, h in before.items())
    # the renumbered list gives the forces of a freshly built one (sums in another order)
    sim.compute_forces(sim.dt)
    f_remap = sim.state.force.copy()
    sim.neighbors.invalidate()
    sim.ensure_neighbors()
    assert sim.neighbors.rebuilds == rebuilds + 1
    sim.compute_forces(sim.dt)
    assert np.abs(f_remap - sim.state.force).max() <= 1e-12 * np.abs(sim.state.force).max()


def test_twin_permute_with_partners_left_unrenumbered_is_detected():
    sim = sheared_bed()
    pairs_before = pairs_by_id(sim)
    perm = np.random.default_rng(5).permutation(sim.state.n)
    nl = sim.neighbors
    old_rows = [nl.partners[nl.start[i]:nl.start[i + 1]].copy() for i in range(sim.state.n)]
    sim.permute(perm)
    nl.partners[:] = np.concatenate([old_rows[i] for i in perm])   # rows moved, partners not renumbered
    assert pairs_by_id(sim) != pairs_before


def test_twin_history_keyed_by_index_would_be_misassigned():
    # the same permutation without the id lookup (springs left in their old slots) must be
    # detected by the comparison above
    sim = sheared_bed()
    before = springs_by_pair(sim)
    perm = np.random.default_rng(5).permutation(sim.state.n)
    old_history = sim.neighbors.history.copy()
    sim.permute(perm)
    sim.neighbors.invalidate()
    sim.ensure_neighbors()
    k = min(old_history.shape[0], sim.neighbors.history.shape[0])
    sim.neighbors.history[:k] = old_history[:k]
    after = springs_by_pair(sim)
    mismatched = [key for key in before if key not in after
                  or not np.array_equal(after[key], before[key])]
    assert len(mismatched) > len(before) // 2


def test_permutation_does_not_change_the_trajectory():
    a, b = sheared_bed(), sheared_bed()
    perm = np.random.default_rng(9).permutation(b.state.n)
    b.permute(perm)
    a.run(steps=200)
    b.run(steps=200)
    order_a = np.argsort(a.state.id)
    order_b = np.argsort(b.state.id)
    length = a.domain.length
    dx = a.state.x[order_a] - b.state.x[order_b]
    dx -= length * np.round(dx / length)          # positions agree modulo the periodic box
    assert np.abs(dx).max() <= 1e-12 * length.max()
    vscale = np.abs(a.state.v).max()
    assert np.abs(a.state.v[order_a] - b.state.v[order_b]).max() <= 1e-9 * vscale


def test_spring_buffers_never_share_memory_across_builds_permutations_and_removals():
    # the packed list reuses its two spring buffers (views of allocations with room to grow):
    # the committed springs and the scratch the pair pass writes must stay distinct memory
    sim = sheared_bed()
    nl = sim.neighbors
    rng = np.random.default_rng(3)
    for k in range(6):
        if k % 3 == 0:
            sim.permute(rng.permutation(sim.state.n))
        elif k % 3 == 1:
            nl.invalidate()
            sim.ensure_neighbors()
        else:
            keep = np.ones(sim.state.n, bool)
            keep[rng.integers(0, sim.state.n)] = False
            sim.backend.remove(sim.system, keep)
        sim.run(steps=3)
        assert nl.history.shape == nl.history_next.shape == (nl.n_pairs, 3)
        assert not np.shares_memory(nl.history, nl.history_next)


def test_twin_shared_spring_buffers_are_detected():
    sim = sheared_bed()
    nl = sim.neighbors
    nl.history_next = nl.history[:]           # a view of the same memory
    assert np.shares_memory(nl.history, nl.history_next)


def _reverse_by_sorting(nl):
    """The reverse index built independently: a stable sort of the slots by partner."""
    n = nl.count.shape[0]
    rev_start = np.concatenate([[0], np.cumsum(np.bincount(nl.partners, minlength=n))])
    return rev_start, np.argsort(nl.partners, kind="stable"), nl.owners()


def test_reverse_index_matches_a_stable_sort_and_follows_permutations_and_removals():
    sim = sheared_bed()
    nl = sim.neighbors
    rng = np.random.default_rng(7)
    for k in range(3):
        got = nl.reverse_index()
        want = _reverse_by_sorting(nl)
        for g, w in zip(got, want):
            assert np.array_equal(g, w)
        if k == 0:
            sim.permute(rng.permutation(sim.state.n))
        else:
            keep = np.ones(sim.state.n, bool)
            keep[rng.integers(0, sim.state.n, 5)] = False
            sim.backend.remove(sim.system, keep)


def test_twin_a_stale_reverse_index_is_detected():
    sim = sheared_bed()
    nl = sim.neighbors
    stale = nl.reverse_index()
    sim.permute(np.random.default_rng(8).permutation(sim.state.n))
    want = _reverse_by_sorting(nl)
    assert not all(np.array_equal(g, w) for g, w in zip(stale, want))
    assert all(np.array_equal(g, w) for g, w in zip(nl.reverse_index(), want))


def test_wrap_moves_only_coordinates_outside_the_box():
    d = gf.Domain((-0.1, 0.0, 0.3), (0.2, 1.0, 0.9), (True, False, True))
    x = np.array([[0.0333, 0.5, 0.61],          # inside on every axis: left bitwise as it is
                  [0.25, 1.5, 0.2],             # outside on x and z (and y, not periodic)
                  [-0.1, 0.0, 0.3]])            # on the lower faces: inside
    before = x.copy()
    d.wrap(x)
    assert np.array_equal(x[0], before[0]) and np.array_equal(x[2], before[2])
    assert x[1, 1] == 1.5
    assert abs(x[1, 0] - (-0.05)) < 1e-12 and abs(x[1, 2] - 0.8) < 1e-12
    assert np.all(x[:, [0, 2]] >= d.lo_array[[0, 2]]) and np.all(x[:, [0, 2]] < d.hi_array[[0, 2]])
