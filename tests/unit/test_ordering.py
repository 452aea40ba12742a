"""Spatial reordering (issue 5): valid permutations, the Morton convention, the Z-curve, kD-tree
leaves, and physics invariance under reordering (with its must-fail twins)."""

import numpy as np
import pytest

from grainflow.geometry.domain import Domain
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.materials import ContactModel, LinearSpringDashpot, Material
from grainflow.ordering import (ORDERINGS, ReorderPolicy, install, kdtree_leaves, morton_code,
                                morton_order, radix_argsort)
from grainflow.simulation import Simulation

D = 1.0e-3


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    dom = Domain((0.0,) * 3, (0.01, 0.012, 0.008), (True, True, False))
    x = rng.uniform(0, 1, (n, 3)) * dom.length
    x[:7, 0] += 0.01          # unwrapped on the periodic axis: must still work
    x[7:9, 0] -= 0.02
    r = rng.uniform(0.4e-3, 0.6e-3, n)
    return x, r, dom


@pytest.mark.parametrize("method", sorted(ORDERINGS))
def test_each_ordering_is_a_permutation(method):
    x, r, dom = _cloud()
    perm = ORDERINGS[method](x, r, dom)
    assert perm.dtype == np.int64 and perm.shape == (x.shape[0],)
    assert np.array_equal(np.sort(perm), np.arange(x.shape[0]))
    for n in (0, 1, 2):
        assert np.array_equal(np.sort(ORDERINGS[method](x[:n], r[:n], dom)), np.arange(n))


def test_morton_code_of_the_issue_example():
    # (3, 4) in an 8 x 8 grid (no z bits): x2 y2 x1 y1 x0 y0 = 0 1 1 0 1 0 = 26
    assert morton_code(3, 4, 0, 3, 3, 0) == 0b011010 == 26
    assert morton_code(4, 3, 0, 3, 3, 0) == 0b100101
    assert morton_code(1, 1, 1, 1, 1, 1) == 0b111
    assert morton_code(1, 0, 0, 1, 1, 1) == 0b100


def _deinterleave(code, bits, ndim):
    c = [0] * ndim
    for b in range(bits):
        for a in range(ndim):
            c[a] |= ((code >> (b * ndim + (ndim - 1 - a))) & 1) << b
    return tuple(c)


@pytest.mark.parametrize("ndim", [2, 3])
def test_morton_order_of_a_grid_is_the_z_curve(ndim):
    m = 8 if ndim == 2 else 4
    bits = 3 if ndim == 2 else 2
    zlen = 1.0 if ndim == 2 else float(m)       # one cell along z: no z bits
    dom = Domain((0.0,) * 3, (float(m), float(m), zlen), (False, False, False))
    axes = [np.arange(m) + 0.5] * 2 + [np.arange(m if ndim == 3 else 1) + 0.5]
    g = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    g = g[np.random.default_rng(3).permutation(g.shape[0])]
    perm = morton_order(g, np.full(g.shape[0], 0.5), dom)     # cells of one diameter = 1
    got = [tuple(int(v) for v in p[:ndim]) for p in np.floor(g[perm])]
    want = [_deinterleave(k, bits, ndim) for k in range(m ** ndim)]
    assert got == want
    if ndim == 2:
        assert got[26] == (3, 4)


def test_radix_argsort_is_stable():
    rng = np.random.default_rng(1)
    keys = rng.integers(0, 2 ** 40, 5000)
    keys[::3] = 77
    perm = radix_argsort(keys, 40)
    assert np.array_equal(perm, np.argsort(keys, kind="stable"))


@pytest.mark.parametrize("axis", ["widest", "cycle"])
def test_kdtree_leaves_equal_counts_contiguous_and_compact(axis):
    x, r, dom = _cloud(3000, seed=2)
    x[:2000, 2] *= 0.2                    # dense bottom, sparse top
    perm, start = kdtree_leaves(x, r, dom, leaf_size=32, axis=axis)
    counts = np.diff(start)
    assert start[0] == 0 and start[-1] == x.shape[0] and counts.min() > 0
    assert counts.max() - counts.min() <= 1 and counts.max() <= 32
    assert np.array_equal(np.sort(perm), np.arange(x.shape[0]))
    # median splits give disjoint leaf boxes: their volumes add up to at most the box volume
    from grainflow.ordering._grid import wrapped_positions
    xw = wrapped_positions(x, dom.lo_array, dom.length, dom.periodic_array)[perm]
    vol = sum(np.prod(xw[a:b].max(0) - xw[a:b].min(0)) for a, b in zip(start[:-1], start[1:]))
    assert vol <= dom.volume * (1 + 1e-9)
    # small leaves where it is dense: leaves in the lower fifth are smaller than the others
    zc = np.array([xw[a:b, 2].mean() for a, b in zip(start[:-1], start[1:])])
    ext = np.array([np.prod(xw[a:b].max(0) - xw[a:b].min(0))
                    for a, b in zip(start[:-1], start[1:])])
    assert np.median(ext[zc < 0.2 * dom.length[2]]) < np.median(ext[zc > 0.4 * dom.length[2]])


# -- invariance ---------------------------------------------------------------------------------
N_INV = 300
STEPS = 1000          # the issue's length; the gas's speed is chosen in docs/reordering.md


def _invariance_case(seed=5):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.4e-3, 0.6e-3, N_INV)
    length = (np.sum(4 / 3 * np.pi * r ** 3) / 0.35) ** (1 / 3)
    x = random_fill((0.0,) * 3, (length,) * 3, r, periodic=(True,) * 3, seed=seed)
    # 1 m/s: at 3 m/s one random permutation at t = 0, without any reordering, already
    # differs from the reference by 0.7-0.9e-12 after 1000 steps (collisions amplify the
    # round-off of another summation order), so the test could not tell reordering from chaos
    v = gaussian_velocities(N_INV, 1.0, seed=seed + 1)
    omega = rng.normal(0, 100.0, (N_INV, 3))
    return x, r, v, omega, length


def _sim(case):
    x, r, v, omega, length = case
    params = LinearSpringDashpot(k_n=2.0e3, restitution=0.8, friction=0.4)
    sim = Simulation(Domain((0.0,) * 3, (length,) * 3, (True,) * 3),
                     [Material("glass", 2500.0)], ContactModel(params), tcoll_ratio=50.0)
    sim.add_particles(x, r, velocities=v, omega=omega)
    return sim


def _by_id(sim):
    st = sim.state
    order = np.argsort(st.id)
    return {k: st.arrays[k][order].copy() for k in ("x", "v", "omega")}


def _difference(a, b, length):
    d = a["x"] - b["x"]
    d -= length * np.round(d / length)                     # modulo the periodic box
    dx = np.abs(d).max() / length
    dv = np.abs(a["v"] - b["v"]).max() / np.abs(b["v"]).max()
    dw = np.abs(a["omega"] - b["omega"]).max() / np.abs(b["omega"]).max()
    return max(dx, dv, dw)


@pytest.fixture(scope="module")
def reference():
    case = _invariance_case()
    sim = _sim(case)
    dt = sim.dt
    sim.run(steps=STEPS, dt=dt)
    assert sim.diagnostics()["contacts"] > 0
    return case, dt, _by_id(sim), sim.neighbors.rebuilds


@pytest.mark.parametrize("method,when", [("morton", "before_rebuild"), ("morton", "after_rebuild"),
                                         ("cell", "before_rebuild"),
                                         ("morton-kdtree", "before_rebuild"),
                                         ("cell", "after_rebuild")])
def test_reordering_every_rebuild_does_not_change_the_physics(reference, method, when):
    case, dt, ref, rebuilds = reference
    sim = _sim(case)
    sim.permute(np.random.default_rng(0).permutation(N_INV))      # start from another order too
    r = install(sim, ReorderPolicy(method, every_rebuilds=1, when=when))
    sim.run(steps=STEPS, dt=dt)
    assert r.reorders >= 10
    assert not np.array_equal(sim.state.id, np.sort(sim.state.id))
    assert _difference(_by_id(sim), ref, case[4]) < 1e-12
    # no extra rebuild in either mode: the list is renumbered with the particles
    assert sim.neighbors.rebuilds == rebuilds


def _broken_permute(sim, perm):
    """A permutation that forgets to move one field (omega): must be detected."""
    st = sim.state
    for spec in st.schema:
        if spec.reordered and spec.name != "omega":
            st.arrays[spec.name] = np.ascontiguousarray(st.arrays[spec.name][perm])
    st._index_of_id = None
    sim.neighbors.invalidate()


def test_must_fail_twin_broken_permutation_is_detected(reference):
    case, dt, ref, _ = reference
    sim = _sim(case)
    sim.permute = lambda perm: _broken_permute(sim, perm)
    install(sim, ReorderPolicy("morton", every_rebuilds=1))
    sim.run(steps=STEPS, dt=dt)
    assert _difference(_by_id(sim), ref, case[4]) > 1e-6


def test_must_fail_twin_perturbed_velocity_is_detected(reference):
    case, dt, ref, _ = reference
    x, r, v, omega, length = case
    v = v.copy()
    v[17, 0] *= 1 + 1e-9
    sim = _sim((x, r, v, omega, length))
    sim.run(steps=STEPS, dt=dt)
    assert _difference(_by_id(sim), ref, length) > 1e-12


def test_auto_picks_a_method_and_never_crashes(reference):
    case, dt, ref, _ = reference
    sim = _sim(case)
    r = install(sim, ReorderPolicy("auto", every_rebuilds=2, max_trial_rounds=3))
    sim.run(steps=STEPS, dt=dt)
    assert r.choices and r.choices[0]["method"] in ("cell", "morton", "morton-kdtree")
    assert set(r.choices[0]["scores"]) == {"cell", "morton", "morton-kdtree"}
    assert _difference(_by_id(sim), ref, case[4]) < 1e-12
    # a change of distribution (half the particles removed) re-runs the trials
    sim.remove_particles(sim.state.x[:, 2] > 0.5 * case[4])
    n_trials = sum(1 for e in r.log if "trial" in e)
    sim.run(steps=200, dt=dt)
    assert sum(1 for e in r.log if "trial" in e) > n_trials


def test_policy_validation():
    with pytest.raises(ValueError, match="one of"):
        ReorderPolicy("hilbert")
    with pytest.raises(ValueError, match="every_rebuilds"):
        ReorderPolicy("morton", every_rebuilds=0)
    with pytest.raises(ValueError, match="when"):
        ReorderPolicy("morton", when="sometimes")
    p = ReorderPolicy("cell", every_steps=50)
    assert p.every_rebuilds is None


def test_kdtree_order_does_not_depend_on_the_thread_count():
    import numba
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(0, 1, (3000, 3)) * [1, 1, 0.2],      # dense bottom
                        rng.uniform(0, 1, (500, 3))])                      # sparse top
    dom = Domain((0.0,) * 3, (1.0,) * 3)
    r = np.full(x.shape[0], 0.005)
    saved = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = ORDERINGS["morton-kdtree"](x, r, dom)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = ORDERINGS["morton-kdtree"](x, r, dom)
    finally:
        numba.set_num_threads(saved)
    assert np.array_equal(one, many) and np.array_equal(np.sort(one), np.arange(x.shape[0]))
