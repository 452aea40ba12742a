"""Pour sources, outlets, particle removal without a rebuild, and the mass balance."""

import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.geometry.outlets import Outlet
from grainflow.geometry.regions import BoxRegion, CylinderRegion, lattice_in_region
from grainflow.geometry.sources import PourSource
from grainflow.io.checkpoint import restore_checkpoint, write_checkpoint

L = 0.01   # [m]
R = 0.4e-3


def _sim(periodic=(True, True, False), walls_axes=(2,), gravity=(0.0, 0.0, -9.81), hi_z=L,
         k_n=1e4):
    mat = gf.Material("glass", 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=k_n, restitution=0.5, friction=0.4))
    dom = gf.Domain((0, 0, 0), (L, L, hi_z), periodic)
    walls = gf.box_walls((0, 0, 0), (L, L, hi_z), axes=walls_axes)
    return gf.Simulation(dom, [mat], cm, gravity=gravity, walls=walls, threads=2)


def _pairs(sim):
    ids = sim.state.id
    p = sim.neighbors.pairs()
    return {tuple(sorted((int(ids[a]), int(ids[b])))) for a, b in p}


def _springs(sim):
    ids = sim.state.id
    out = {}
    nl = sim.neighbors
    for i in range(sim.state.n):
        for s in range(nl.start[i], nl.start[i + 1]):
            j = nl.partners[s]
            out[(int(ids[i]), int(ids[j]))] = nl.history[s].copy()
    return out


def test_removal_keeps_list_valid_and_springs():
    """Removing particles compacts the list: same pairs and springs as a fresh rebuild, and the
    following steps are identical to a run that rebuilds after the removal."""
    def make():
        s = _sim(periodic=(True, True, True), walls_axes=(), gravity=(0, 0, 0))
        r = np.full(500, R)
        s.add_particles(random_fill((0, 0, 0), (L, L, L), r, periodic=(True,) * 3, seed=4), r,
                        velocities=gaussian_velocities(500, 0.5, seed=5))
        s.run(steps=300)
        return s
    a, b = make(), make()
    rng = np.random.default_rng(1)
    mask = rng.random(a.state.n) < 0.2
    gone = set(a.state.id[mask].tolist())
    before = {p for p in _pairs(a) if not (set(p) & gone)}
    springs_before = _springs(a)
    rebuilds = a.neighbors.rebuilds
    a.remove_particles(mask)
    assert a.neighbors.valid and a.neighbors.rebuilds == rebuilds
    assert _pairs(a) == before                     # the survivors' pairs, nothing else
    after = _springs(a)
    assert any(np.any(h != 0) for h in after.values())
    assert all(np.array_equal(h, springs_before[key]) for key, h in after.items())
    b.remove_particles(mask)
    b.neighbors.invalidate()                       # b rebuilds, springs transferred by id
    a.run(steps=100)
    b.run(steps=100)
    scale = np.abs(b.state.v).max()
    assert np.abs(a.state.v - b.state.v).max() <= 1e-12 * scale


def test_pour_rate_no_overlap_and_mass_balance_every_step(tmp_path):
    sim = _sim(hi_z=2 * L, k_n=100.0)
    region = BoxRegion((0.0, 0.0, 1.2 * L), (L, L, 1.8 * L))
    src = PourSource("top", region, rate=1.0e5, radius_min=0.35e-3, radius_max=0.45e-3,
                     velocity=(0.0, 0.0, -1.0), interval=2e-3, seed=3).attach(sim)
    out = Outlet("floor", point=(0, 0, 0.8 * L), normal=(0, 0, -1),
                 csv_path=str(tmp_path / "out.csv")).attach(sim)
    checks = []

    def balance(s):
        checks.append(s.state.n == s.added_count - s.removed_count)
        checks.append(s.removed_count == out.removed_count)
        checks.append(s.added_count == src.inserted)
    sim.add_hook(balance, "post_step")
    first = []

    def overlaps_after_insert(s):
        if s.state.n and not first:
            x, r = s.state.x, s.state.radius
            d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(s.state.n)
            first.append(float((d - (r[:, None] + r[None])).min()))
    sim.add_hook(overlaps_after_insert, "post_step")
    sim.run(time=0.02)
    assert all(checks) and len(checks) == 3 * sim.step_count
    assert first and first[0] > 0.0                      # inserted without overlaps
    # rate: everything due was placed (plenty of room)
    # rate: at the last insertion (the last multiple of the interval before the last step's
    # pre-force stage) everything due was placed, since there is plenty of room
    t_last = 2e-3 * np.floor((sim.time - sim._last_dt) / 2e-3 + 1e-9)
    assert src.inserted == int(np.floor(1.0e5 * t_last + 1e-9))
    assert src.owed == 0
    assert src.inserted >= 1.0e5 * 0.018
    assert out.removed_count > 0                         # the fall reached the outlet
    t, n, m = out.history()
    csv = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1, ndmin=2)
    assert csv.shape[0] == len(t) and csv[-1, 3] == out.removed_count
    assert m[-1] == pytest.approx(sim.removed_mass, rel=1e-12)


def test_pour_owes_what_does_not_fit():
    sim = _sim()
    region = BoxRegion((0.0, 0.0, 0.0), (L, L, 1.2 * R * 2))   # one thin layer
    src = PourSource("tight", region, rate=1.0e7, radius=R, interval=1.0, seed=0,
                     max_attempts=5).attach(sim)
    sim.time = 1e-3                                 # 1e4 particles due
    src.apply(sim)
    layer = (L / (2 * R)) ** 2
    assert 0 < src.inserted < layer                 # at most one layer fits
    assert src.owed == src.due(sim.time) > 0


def test_region_lattice_and_cylinder():
    cyl = CylinderRegion((0.005, 0.005, 0.0), (0, 0, 1), 0.004, 0.01)
    pts = lattice_in_region(cyl, R, solid_fraction=0.4)
    assert pts.shape[0] > 100 and np.all(cyl.contains(pts, R))
    spacing = np.diff(np.unique(pts[:, 2]))[0]
    assert spacing == pytest.approx(2 * R * (np.pi / (6 * 0.4)) ** (1 / 3), rel=1e-9)
    with pytest.raises(ValueError, match="solid_fraction"):
        lattice_in_region(cyl, R, solid_fraction=0.6)
    rng = np.random.default_rng(0)
    s = cyl.sample(rng, 2000)
    assert np.all(cyl.contains(s, 0.0))


def test_source_and_outlet_state_restart(tmp_path):
    def make():
        s = _sim(hi_z=2 * L, k_n=100.0)
        PourSource("top", BoxRegion((0, 0, 1.2 * L), (L, L, 1.8 * L)), rate=5e4, radius=R,
                   velocity=(0.0, 0.0, -1.0), interval=2e-3, seed=9).attach(s)
        Outlet("floor", point=(0, 0, 0.8 * L), normal=(0, 0, -1)).attach(s)
        return s
    a = make()
    a.run(time=0.012)
    write_checkpoint(tmp_path / "c.h5", a)
    b = make()
    restore_checkpoint(tmp_path / "c.h5", b)
    for s in (a, b):
        s.run(time=0.008)
    assert b.state.n == a.state.n and b.added_count == a.added_count
    assert b.removed_count == a.removed_count > 0
    assert np.array_equal(b.state.x, a.state.x)
