"""The three workloads of the grainflow-LAMMPS comparison (engine issue 12, section 2).

- ``gas``: the frictional homogeneous cooling box of :mod:`grainflow.cases.throughput`
  (fully periodic, d = 1 mm, LSD k_n = 1e4 N/m, e = 0.9, mu = 0.3, random fill at phi);
- ``bed``: N spheres settled under gravity in a closed box of 6 plane walls, built and
  settled by grainflow (:func:`settle_bed`, cached in an .npz keyed by N and every parameter);
- ``builtin``: the 2,000-particle built-in case (``grainflow run`` without a case file,
  ``cases/builtin/settling_bed.toml``) from its initial state.

Only grainflow's public API is used (``Simulation``, ``add_particles``, ``run``, ``state.*``,
``diagnostics()``, ``neighbors.rebuilds``, ``grainflow.cases.throughput``, the case loader,
``PlaneWall``, ``ordering.install`` / ``ReorderPolicy``). :func:`lammps_description` reads
a built Simulation (domain, walls, gravity, contact parameters, dt, skin, state) and returns
what ``benchmarks/lammps/write_lammps_case.py`` needs to write the same case for LAMMPS, so
both codes get one state and one set of parameters.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

WORKLOADS = ("gas", "bed", "builtin")
BED_FORMAT = 1
"""Version of the cached bed file layout and settling procedure (part of the cache key)."""


# -- variants -------------------------------------------------------------------------------
def variant_method(variant: str, best_method: str = "cell") -> str | None:
    """The ordering a variant installs: None for ``default``, ``best_method`` for ``best``,
    else the variant itself (an ordering name: none, cell, morton, morton-kdtree, auto)."""
    if variant == "default":
        return None
    return best_method if variant == "best" else variant


def variant_label(variant: str, best_method: str = "cell") -> str:
    return f"best ({best_method})" if variant == "best" else variant


def apply_variant(sim, variant: str, best_method: str = "cell", best_every: int = 10):
    """``default``: the Simulation as built (no extra options; cell reordering); ``none``: no
    reordering; ``best``: spatial reordering
    ``ReorderPolicy(method=best_method, every_rebuilds=best_every)`` installed; an ordering
    name: that ordering with the same interval. Returns the Reorderer (None for default)."""
    method = variant_method(variant, best_method)
    if method is None:
        return None
    if method == "none":                   # switch the default reordering off
        from grainflow.ordering import uninstall
        uninstall(sim)
        return None
    from grainflow.ordering import ReorderPolicy, install
    return install(sim, ReorderPolicy(method=method, every_rebuilds=best_every))


# -- gas ------------------------------------------------------------------------------------
def gas_state(n: int, phi: float, seed: int = 1) -> dict:
    """The initial state of :func:`grainflow.cases.throughput.initial_state` as arrays."""
    from grainflow.cases.throughput import initial_state
    s = initial_state(n, phi, seed)
    return {"x": s["x"], "v": s["v"], "radius": np.full(n, s["radius"]),
            "length": np.float64(s["length"])}


def cached_gas_state(n: int, phi: float, cache_dir: Path, seed: int = 1) -> dict:
    """:func:`gas_state`, read from ``cache_dir/gas_n{N}_phi{phi}_seed{seed}.npz`` when
    present, else made and cached (the random fill of 1e6 spheres takes about a minute)."""
    path = Path(cache_dir) / f"gas_n{n}_phi{phi:g}_seed{seed}.npz"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, **gas_state(n, phi, seed))
        tmp.replace(path)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def gas_simulation(state: dict, phi: float, threads: int | None, seed: int = 1):
    """The benchmark Simulation of :func:`grainflow.cases.throughput.build` with the
    Simulation's default settings (cell reordering since issue 12)."""
    from grainflow.cases.throughput import build
    radius = np.asarray(state["radius"])
    s = {"x": state["x"], "v": state["v"], "radius": float(radius.flat[0]),
         "length": float(state["length"])}
    return build(s["x"].shape[0], phi, threads, seed, s, "default")


# -- bed ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BedParams:
    """The settled bed: ``n`` monodisperse spheres of ``diameter`` [m] and ``density``
    [kg/m^3], LSD ``k_n`` [N/m], ``restitution``, ``friction``, ``k_t_ratio``,
    ``eta_t_ratio`` for particle-particle and particle-wall contacts alike (the built-in
    case's law by default), gravity ``gravity`` [m/s^2] along -z, in a closed cube whose
    edge makes the random fill (``seed``) a solid fraction ``fill_fraction``; settled until
    (kinetic + rotational energy) / (N m g d) < ``settle_tol``, at least for the free-fall
    time of the box height, at most ``max_settle_time`` [s] of simulated time."""

    n: int
    diameter: float = 2.0e-3
    density: float = 2500.0
    k_n: float = 1000.0
    restitution: float = 0.9
    friction: float = 0.3
    k_t_ratio: float = 2.0 / 7.0
    eta_t_ratio: float = 0.5
    gravity: float = 9.81
    fill_fraction: float = 0.3
    seed: int = 1
    settle_tol: float = 1.0e-4
    settle_chunk: int = 500
    max_settle_time: float = 1.0

    def key(self) -> str:
        text = json.dumps({**asdict(self), "format": BED_FORMAT}, sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:12]

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def mass(self) -> float:
        return self.density * math.pi / 6.0 * self.diameter ** 3

    def box_length(self) -> float:
        return (self.n * math.pi / 6.0 * self.diameter ** 3 / self.fill_fraction) ** (1 / 3)


def bed_simulation(p: BedParams, x, v, omega, threads: int | None):
    """The bed Simulation: closed box of 6 plane walls, gravity -z, defaults otherwise."""
    from grainflow.geometry.domain import Domain
    from grainflow.geometry.walls import PlaneWall
    from grainflow.materials import ContactModel, LinearSpringDashpot, Material
    from grainflow.simulation import Simulation

    length = p.box_length()
    lo, hi = (0.0, 0.0, 0.0), (length, length, length)
    walls = []
    for a in range(3):
        n_lo = [0.0, 0.0, 0.0]
        n_lo[a] = 1.0
        n_hi = [0.0, 0.0, 0.0]
        n_hi[a] = -1.0
        walls += [PlaneWall(lo, tuple(n_lo)), PlaneWall(hi, tuple(n_hi))]
    law = LinearSpringDashpot(k_n=p.k_n, restitution=p.restitution, friction=p.friction,
                              k_t_ratio=p.k_t_ratio, eta_t_ratio=p.eta_t_ratio)
    sim = Simulation(Domain(lo, hi, (False, False, False)), [Material("glass", p.density)],
                     ContactModel(law, law), gravity=(0.0, 0.0, -p.gravity), walls=walls,
                     threads=threads)
    sim.add_particles(x, p.radius, velocities=v, omega=omega)
    return sim


def load_bed_npz(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    out["info"] = json.loads(str(out.pop("info_json")))
    return out


def settle_bed(p: BedParams, threads: int | None, cache_dir: Path, log=print) -> dict:
    """The settled bed state (``x``, ``v``, ``omega``, ``radius`` arrays and ``info``), read
    from ``cache_dir/bed_n{N}_{key}.npz`` when present, else built and cached: random
    fill of the box, then runs of ``settle_chunk`` steps until settled (see
    :class:`BedParams`). Settling uses cell reordering for speed, but the state is stored in
    insertion (fill) order, so the default variant starts from an unsorted memory layout."""
    cache_dir = Path(cache_dir)
    path = cache_dir / f"bed_n{p.n}_{p.key()}.npz"
    if path.exists():
        log(f"bed N={p.n}: settled state from the cache {path}")
        return load_bed_npz(path)
    from grainflow.geometry.fill import random_fill
    from grainflow.ordering import ReorderPolicy, install

    t0 = time.perf_counter()
    length = p.box_length()
    x = random_fill((0.0,) * 3, (length,) * 3, np.full(p.n, p.radius),
                    periodic=(False, False, False), seed=p.seed, max_attempts=100000)
    zeros = np.zeros((p.n, 3))
    sim = bed_simulation(p, x, zeros, zeros, threads)
    install(sim, ReorderPolicy(method="cell", every_rebuilds=10))
    scale = p.n * p.mass * p.gravity * p.diameter
    min_steps = int(math.ceil(math.sqrt(2.0 * length / p.gravity) / sim.dt))
    max_steps = int(math.ceil(p.max_settle_time / sim.dt))
    log(f"bed N={p.n}: box {length * 1e3:.2f} mm, dt {sim.dt:.4g} s; settling (at least "
        f"{min_steps} steps, at most {max_steps}, until KE/(N m g d) < {p.settle_tol:g})")
    steps, ratio, d = 0, math.inf, {}
    while steps < max_steps:
        sim.run(steps=p.settle_chunk)
        steps += p.settle_chunk
        d = sim.diagnostics()
        ratio = (d["kinetic_energy"] + d["rotational_energy"]) / scale
        if steps % (20 * p.settle_chunk) == 0:
            log(f"  step {steps}: KE/(N m g d) = {ratio:.3g}, contacts {d['contacts']}, "
                f"wall contacts {d['wall_contacts']}")
        if steps >= min_steps and ratio < p.settle_tol:
            break
    settled = bool(ratio < p.settle_tol)
    if not settled:
        log(f"  WARNING: not settled after {steps} steps (KE/(N m g d) = {ratio:.3g})")
    st = sim.state
    order = np.argsort(np.asarray(st.id), kind="stable")     # back to fill order
    info = {"params": asdict(p), "format": BED_FORMAT, "settle_steps": steps,
            "settle_time": steps * sim.dt, "ke_ratio": ratio, "settled": settled,
            "contacts": int(d.get("contacts", 0)), "wall_contacts": int(d.get("wall_contacts", 0)),
            "bed_height": float(st.x[:, 2].max() + p.radius), "box_length": length,
            "dt": sim.dt, "wall_seconds": time.perf_counter() - t0}
    state = {"x": np.array(st.x[order]), "v": np.array(st.v[order]),
             "omega": np.array(st.omega[order]), "radius": np.array(st.radius[order])}
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez(tmp, **state, info_json=json.dumps(info))
    tmp.replace(path)
    log(f"  settled in {steps} steps ({info['wall_seconds']:.0f} s): KE/(N m g d) = "
        f"{ratio:.3g}, {info['contacts']} contacts, {info['wall_contacts']} wall contacts, "
        f"bed height {info['bed_height'] * 1e3:.1f} mm; cached in {path}")
    return {**state, "info": info}


# -- built-in case --------------------------------------------------------------------------
def builtin_simulation(threads: int | None):
    """``grainflow run`` without a case file: the built-in settling bed, as the loader builds
    it (its defaults: cell reordering since issue 12)."""
    from grainflow.io.case_loader import build_simulation, load_builtin_case
    return build_simulation(load_builtin_case(), threads=threads)


def case_simulation(case: str, threads: int | None, cache_dir: Path, bed_n: int = 10000,
                    gas_n: int = 20000, settle_threads: int | None = None):
    """The Simulation of one workload for the side-by-side scripts (``benchmarks/workers.py``,
    ``benchmarks/dynamic_passes.py``): the built-in case, the settled bed of ``bed_n``
    spheres (settled on ``settle_threads``, default ``threads``, when not cached) or the
    phi = 0.3 gas of ``gas_n``; ``threads`` chunks."""
    if case == "builtin":
        return builtin_simulation(threads)
    if case == "bed":
        p = BedParams(n=bed_n)
        st = settle_bed(p, threads if settle_threads is None else settle_threads, cache_dir)
        return bed_simulation(p, st["x"], st["v"], st["omega"], threads)
    if case == "gas":
        return gas_simulation(cached_gas_state(gas_n, 0.3, cache_dir), 0.3, threads)
    raise ValueError(f"case: expected one of {', '.join(WORKLOADS)}, got {case!r}")


def builtin_steps(sim) -> int:
    """The built-in case's length in steps: end_time / dt, rounded up as ``Simulation.run``
    rounds it."""
    from grainflow.io.case_loader import load_builtin_case
    return int(math.ceil(load_builtin_case().time.end_time / sim.dt - 1e-9))


# -- silo (profiles only) ---------------------------------------------------------------------
def silo_simulation(threads: int | None):
    """The quick hopper validation's silo (grainflow.cases.hopper: cylinder of 24 d, bottom
    disk with an orifice of 6 d, two surfaces of revolution) filled with its unsettled lattice
    of spheres up to 16 d (about 5,400); for kernel profiles of walls of revolution, not part
    of the LAMMPS comparison."""
    from grainflow.cases import hopper
    from grainflow.geometry.regions import CylinderRegion, lattice_in_region
    d = hopper.DIAMETER
    sim = hopper._simulation(24.0, 25.0, 6.0, threads, hopper.contact_model())
    region = CylinderRegion((0, 0, 0), (0, 0, 1), 12.0 * d, 25.0 * d)
    x = lattice_in_region(region, 0.525 * d, spacing=2.0 * 0.525 * d * 1.02)
    x = x[x[:, 2] <= 16.0 * d]
    radii = np.random.default_rng(1).uniform(0.475, 0.525, x.shape[0]) * d
    sim.add_particles(x, radii)
    return sim


# -- LAMMPS ---------------------------------------------------------------------------------
def _law(params) -> dict:
    from grainflow.materials import LinearSpringDashpot
    if not isinstance(params, LinearSpringDashpot):
        raise ValueError(f"LAMMPS mapping: only the LSD law is mapped, got {type(params).__name__}")
    if params.rolling_friction != 0.0:
        raise ValueError("LAMMPS mapping: rolling friction is not mapped")
    return {"k_n": params.k_n, "restitution": params.restitution, "friction": params.friction,
            "k_t_ratio": params.k_t_ratio, "eta_t_ratio": params.eta_t_ratio}


def lammps_description(sim) -> dict:
    """What the LAMMPS writer needs, read from a built (not yet run) Simulation: state
    (``x``, ``v``, ``omega``, ``radius``), ``density``, box, periodicity, the pp and pw LSD
    laws, axis-aligned plane walls as ``(axis, lo, hi)``, gravity, ``dt`` and ``skin``.
    Raises ValueError for what the mapping does not cover (several materials, per-pair
    overrides, polydispersity, non-LSD laws, moving or oblique walls, meshes)."""
    from grainflow.geometry.walls import PlaneWall
    if len(sim.materials) != 1:
        raise ValueError("LAMMPS mapping: one particle material only")
    c = sim.contacts
    if c.pairs or c.walls or getattr(sim, "meshes", []):
        raise ValueError("LAMMPS mapping: per-pair overrides and mesh walls are not mapped")
    st = sim.state
    radius = np.array(st.radius)
    if not np.allclose(radius, radius[0], rtol=1e-12, atol=0.0):
        raise ValueError("LAMMPS mapping: monodisperse spheres only (gamma = eta/m_eff)")
    lo = np.asarray(sim.domain.lo, float)
    hi = np.asarray(sim.domain.hi, float)
    periodic = tuple(bool(p) for p in sim.domain.periodic)
    sides: dict[str, list] = {}
    for w in sim.walls:
        if not isinstance(w, PlaneWall) or any(u != 0.0 for u in w.velocity):
            raise ValueError("LAMMPS mapping: only fixed plane walls are mapped")
        n = np.asarray(w.normal)
        a = int(np.argmax(np.abs(n)))
        if abs(abs(n[a]) - 1.0) > 1e-12:
            raise ValueError(f"LAMMPS mapping: wall normal {w.normal} is not axis-aligned")
        ax = "xyz"[a]
        entry = sides.setdefault(ax, [ax, None, None])
        entry[1 if n[a] > 0 else 2] = float(w.point[a])
    walls = [tuple(sides[ax]) for ax in "xyz" if ax in sides]
    for ax, wlo, whi in walls:
        a = "xyz".index(ax)
        if periodic[a]:
            raise ValueError(f"LAMMPS mapping: wall on the periodic axis {ax}")
        if (wlo is not None and wlo < lo[a]) or (whi is not None and whi > hi[a]):
            raise ValueError(f"LAMMPS mapping: wall on {ax} outside the box")
    g = np.asarray(sim.gravity, float)
    # no domain cut along gravity (a settled bed would leave the upper ranks empty)
    processors = "* * 1" if (g[2] != 0.0 and g[0] == 0.0 and g[1] == 0.0) else None
    return {"x": np.array(st.x), "v": np.array(st.v), "omega": np.array(st.omega),
            "radius": radius, "density": float(sim.materials[0].density),
            "box_lo": lo, "box_hi": hi, "periodic": periodic,
            "pp": _law(c.particle_particle), "pw": _law(c.particle_wall), "walls": walls,
            "gravity": g if np.any(g != 0.0) else None, "processors": processors,
            "dt": float(sim.dt), "skin": float(sim.skin)}


def write_lammps(desc: dict, directory: Path, steps: int, warmup_steps: int) -> dict:
    """Write the LAMMPS case of a :func:`lammps_description` (thermo at the first and last
    step only; the final kinetic energies and contact counts printed after the runs)."""
    import write_lammps_case as wlc          # benchmarks/lammps/ (on sys.path)
    pp = desc["pp"]
    return wlc.write_lammps_case(
        directory, desc["x"], desc["v"], desc["radius"], desc["density"], desc["box_lo"],
        desc["box_hi"], pp["k_n"], pp["restitution"], pp["friction"],
        k_t_ratio=pp["k_t_ratio"], eta_t_ratio=pp["eta_t_ratio"], dt=desc["dt"],
        steps=steps, skin=desc["skin"], periodic=desc["periodic"], omegas=desc["omega"],
        thermo_every=max(1, int(steps)), walls=desc["walls"] or None,
        wall_law=desc["pw"], gravity=desc["gravity"], processors=desc["processors"],
        warmup_steps=warmup_steps, final_state=True)


def final_contacts(sim) -> tuple[int, int] | None:
    """Contacts (pairs with centre distance < r_i + r_j, periodic images included) and wall
    contacts (sphere-wall overlap > 0) of the current positions, counted from
    ``state.x`` / ``state.radius`` as LAMMPS's ``compute contact/atom`` counts them after the
    run (grainflow's own ``diagnostics()["contacts"]`` is from the last force evaluation,
    one step earlier). None without scipy."""
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        return None
    st = sim.state
    x = np.array(st.x, dtype=np.float64)
    r = np.asarray(st.radius, dtype=np.float64)
    lo = np.asarray(sim.domain.lo, float)
    length = np.asarray(sim.domain.hi, float) - lo
    per = np.asarray(sim.domain.periodic, bool)
    x -= lo
    box = np.where(per, length, 4.0 * length + 4.0 * r.max())
    x[:, per] = np.mod(x[:, per], length[per])
    x[:, per] = np.where(x[:, per] >= length[per], 0.0, x[:, per])
    x[:, ~per] += 1.5 * length[~per] + 2.0 * r.max()       # away from the fake period
    tree = cKDTree(x, boxsize=box)
    pairs = tree.query_pairs(2.0 * r.max(), output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d -= np.where(per, length, 0.0) * np.round(d / np.where(per, length, 1.0))
    contacts = int(np.sum(np.einsum("ij,ij->i", d, d) < (r[pairs[:, 0]] + r[pairs[:, 1]]) ** 2))
    walls = sum(int(np.sum(w.overlap(np.asarray(st.x), r) > 0.0)) for w in sim.walls)
    return contacts, walls


def digest(x: np.ndarray) -> str:
    """A short hash of an array's bytes (checks that both codes start from one state)."""
    return hashlib.sha1(np.ascontiguousarray(x, dtype=np.float64).tobytes()).hexdigest()[:16]
