"""Write a LAMMPS case (data file + input script) equivalent to a grainflow run.

The contact law written here is LAMMPS ``pair_style gran/hooke/history``
configured to reproduce grainflow's linear spring-dashpot (LSD) model:

* normal:      F_n = k_n * delta + eta_n * d(delta)/dt,
               eta_n = 2 sqrt(m_eff k_n) |ln e| / sqrt(pi^2 + ln^2 e),
               m_eff = m_1 m_2 / (m_1 + m_2)
* tangential:  spring k_t = k_t_ratio * k_n acting on the accumulated
               tangential displacement (contact history), dashpot
               eta_t = eta_t_ratio * eta_n, Coulomb limit |F_t| <= mu |F_n|.

LAMMPS conventions (doc/src/pair_gran.rst, src/GRANULAR/pair_gran_hooke_history.cpp,
version 29Sep2021 as packaged by Debian 12):

    pair_style gran/hooke/history Kn Kt gamma_n gamma_t xmu dampflag
    F = (Kn delta n - m_eff gamma_n v_n) - (Kt Delta s_t + m_eff gamma_t v_t)

so ``Kn``/``Kt`` are in [N/m] and ``gamma_n``/``gamma_t`` are in [1/s] and are
multiplied by each pair's m_eff internally.  Hence gamma_n = eta_n / m_eff and
gamma_t = eta_t / m_eff.  Because eta_n ~ sqrt(m_eff), this mapping is exact
only when every pair has the same m_eff (monodisperse, single density); for
polydisperse input the mean particle mass is used and a warning is printed.
``dampflag = 1`` enables the tangential dashpot.  The Coulomb cap uses the
absolute value of the *total* normal force (spring + dashpot), and when it is
active the stored tangential displacement is rescaled so that
|Kt Delta s_t + m_eff gamma_t v_t| = mu |F_n|.  The tangential displacement is
integrated as Delta s_t += v_t,rel dt and projected onto the current tangent
plane every step (not rotated with length preserved).  No ``limit_damping`` is
used, so the normal force may become slightly attractive at the end of a
contact; the contact ends when delta = 0, which is what makes the analytic
restitution coefficient e exact for this model.

Run requirements honoured in the generated input: ``atom_style sphere``,
``comm_modify vel yes`` (granular pair styles need ghost velocities),
``newton off`` (as in all LAMMPS granular examples), ``fix nve/sphere``,
``neighbor <skin> bin`` and ``neigh_modify delay 0 every 1 check yes``.

Units are SI throughout (``units si``): [m], [kg], [s], [N], [J].

Also provides a standalone initial-state generator for the benchmark case
(fully periodic cube, monodisperse spheres, random non-overlapping positions,
Gaussian velocities) so LAMMPS can be run without grainflow.

CLI examples::

    python benchmarks/lammps/write_lammps_case.py --n 100000 --phi 0.3 \
        --steps 2000 --out /tmp/lmp_case --seed 1
    python benchmarks/lammps/write_lammps_case.py --from-npz state.npz \
        --steps 2000 --out /tmp/lmp_case
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

DATA_FILE = "data.grainflow"
INPUT_FILE = "in.grainflow"
META_FILE = "case.json"

# Benchmark case defaults (LSD model).
DEFAULT_DIAMETER = 1.0e-3  # [m]
DEFAULT_DENSITY = 2500.0  # [kg/m^3]
DEFAULT_K_N = 1.0e4  # [N/m]
DEFAULT_RESTITUTION = 0.9  # [-]
DEFAULT_FRICTION = 0.3  # [-]
DEFAULT_RMS_SPEED = 1.0  # [m/s], rms of |v|; per-component std = 1/sqrt(3)


# ---------------------------------------------------------------------------
# Contact-model parameters
# ---------------------------------------------------------------------------

def damping_ratio_factor(restitution: float) -> float:
    """Return |ln e| / sqrt(pi^2 + ln^2 e) [-] for restitution e in (0, 1]."""
    if not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution must be in (0, 1], got {restitution}")
    ln_e = math.log(restitution)
    return abs(ln_e) / math.sqrt(math.pi**2 + ln_e**2)


def normal_damping(m_eff: float, k_n: float, restitution: float) -> float:
    """Normal dashpot eta_n = 2 sqrt(m_eff k_n) |ln e|/sqrt(pi^2+ln^2 e) [kg/s].

    Parameters: m_eff [kg], k_n [N/m], restitution [-].
    """
    return 2.0 * math.sqrt(m_eff * k_n) * damping_ratio_factor(restitution)


def contact_time(m_eff: float, k_n: float, eta_n: float) -> float:
    """Duration of a damped linear contact t_c = pi / omega_d [s].

    omega_d = sqrt(k_n/m_eff - (eta_n/(2 m_eff))^2).
    Parameters: m_eff [kg], k_n [N/m], eta_n [kg/s].
    """
    omega_sq = k_n / m_eff - (eta_n / (2.0 * m_eff)) ** 2
    if omega_sq <= 0.0:
        raise ValueError("overdamped contact: no finite contact time")
    return math.pi / math.sqrt(omega_sq)


def sphere_mass(radius, density):
    """Mass of a sphere (4/3) pi r^3 rho [kg]; radius [m], density [kg/m^3]."""
    return (4.0 / 3.0) * np.pi * np.asarray(radius, float) ** 3 * np.asarray(density, float)


def lammps_parameters(radii, density, k_n, restitution, friction,
                      k_t_ratio=2.0 / 7.0, eta_t_ratio=0.5, dt=None):
    """Map grainflow LSD parameters to ``pair_style gran/hooke/history`` values.

    Parameters
    ----------
    radii : array_like
        Particle radii [m].
    density : float or array_like
        Particle density [kg/m^3].
    k_n : float
        Normal spring stiffness [N/m].
    restitution : float
        Normal coefficient of restitution e [-].
    friction : float
        Coulomb friction coefficient mu [-].
    k_t_ratio : float
        k_t / k_n [-].
    eta_t_ratio : float
        eta_t / eta_n [-].
    dt : float, optional
        Time step [s]; default t_c / 50.

    Returns
    -------
    dict
        ``m_eff`` [kg], ``eta_n`` [kg/s], ``eta_t`` [kg/s], ``k_t`` [N/m],
        ``gamma_n`` [1/s], ``gamma_t`` [1/s], ``t_c`` [s], ``dt`` [s],
        ``monodisperse`` [bool] and the inputs.
    """
    masses = np.broadcast_to(sphere_mass(radii, density), np.shape(radii))
    m_mean = float(np.mean(masses))
    mono = bool(np.allclose(masses, m_mean, rtol=1e-12, atol=0.0))
    if not mono:
        print("warning: masses are not uniform; LAMMPS multiplies gamma by each "
              "pair's m_eff, so eta_n ~ sqrt(m_eff) is reproduced exactly only "
              "for pairs with the mean mass", file=sys.stderr)
    m_eff = 0.5 * m_mean  # m1 m2 / (m1 + m2) for equal masses
    eta_n = normal_damping(m_eff, k_n, restitution)
    eta_t = eta_t_ratio * eta_n
    t_c = contact_time(m_eff, k_n, eta_n)
    return {
        "k_n": float(k_n),
        "k_t": float(k_t_ratio * k_n),
        "restitution": float(restitution),
        "friction": float(friction),
        "k_t_ratio": float(k_t_ratio),
        "eta_t_ratio": float(eta_t_ratio),
        "m_eff": m_eff,
        "eta_n": eta_n,
        "eta_t": eta_t,
        "gamma_n": eta_n / m_eff,
        "gamma_t": eta_t / m_eff,
        "t_c": t_c,
        "dt": float(dt) if dt is not None else t_c / 50.0,
        "monodisperse": mono,
    }


def lammps_wall_parameters(radii, density, k_n, restitution, friction,
                           k_t_ratio=2.0 / 7.0, eta_t_ratio=0.5):
    """Map grainflow's LSD particle-wall parameters to ``fix wall/gran hooke/history``.

    The wall is a partner of infinite mass: grainflow uses m_eff = m_i for a wall contact
    (``kernels/pair_body.wall_contact``) and so does LAMMPS (``meff = rmass[i]`` in
    ``FixWallGran``), so gamma_n = eta_n(m) / m with eta_n(m) = 2 sqrt(m k_n) |ln e| /
    sqrt(pi^2 + ln^2 e), i.e. 1/sqrt(2) of the particle-particle gamma_n at equal k_n and e.
    Exact for a monodisperse system of one density (the mean mass is used otherwise).
    Returns ``k_n``, ``k_t`` [N/m], ``gamma_n``, ``gamma_t`` [1/s], ``friction``, ``m_eff``
    [kg], ``eta_n`` [kg/s], ``t_c`` [s] and the inputs.
    """
    masses = np.broadcast_to(sphere_mass(radii, density), np.shape(radii))
    m = float(np.mean(masses))
    eta_n = normal_damping(m, k_n, restitution)
    return {
        "k_n": float(k_n), "k_t": float(k_t_ratio * k_n), "restitution": float(restitution),
        "friction": float(friction), "k_t_ratio": float(k_t_ratio),
        "eta_t_ratio": float(eta_t_ratio), "m_eff": m, "eta_n": eta_n,
        "eta_t": eta_t_ratio * eta_n, "gamma_n": eta_n / m,
        "gamma_t": eta_t_ratio * eta_n / m, "t_c": contact_time(m, k_n, eta_n),
    }


# ---------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------

def _write_rows(fh, fmt: str, columns, chunk: int = 200_000) -> None:
    """Write rows formatted with ``fmt`` from a list of 1-D column arrays."""
    n = len(columns[0])
    row_fmt = fmt + "\n"
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        block = zip(*(c[start:stop].tolist() for c in columns))
        fh.write("".join(row_fmt % row for row in block))


def write_data_file(path, positions, velocities, radii, density, box_lo, box_hi,
                    omegas=None, periodic=(True, True, True)) -> None:
    """Write a LAMMPS ``atom_style sphere`` data file.

    Atoms lines are ``id type diameter density x y z`` and Velocities lines
    are ``id vx vy vz wx wy wz``.  Positions [m] are wrapped into the box in
    periodic directions; velocities [m/s]; omegas [rad/s] (default 0);
    radii [m]; density [kg/m^3] scalar or per particle; box bounds [m].
    """
    pos = np.array(positions, dtype=float, copy=True)
    vel = np.asarray(velocities, dtype=float)
    n = pos.shape[0]
    if pos.shape != (n, 3) or vel.shape != (n, 3):
        raise ValueError("positions and velocities must have shape (N, 3)")
    rad = np.broadcast_to(np.asarray(radii, float), (n,))
    rho = np.broadcast_to(np.asarray(density, float), (n,))
    omg = np.zeros((n, 3)) if omegas is None else np.asarray(omegas, float)
    lo = np.asarray(box_lo, float)
    hi = np.asarray(box_hi, float)
    length = hi - lo
    for k in range(3):
        if periodic[k]:
            pos[:, k] = lo[k] + np.mod(pos[:, k] - lo[k], length[k])
            # guard against round-off landing exactly on hi
            pos[pos[:, k] >= hi[k], k] = lo[k]
    ids = np.arange(1, n + 1)
    types = np.ones(n, dtype=int)
    with open(path, "w") as fh:
        fh.write("LAMMPS data file written by grainflow benchmarks/lammps/"
                 "write_lammps_case.py (units si)\n\n")
        fh.write(f"{n} atoms\n1 atom types\n\n")
        for k, ax in enumerate("xyz"):
            fh.write(f"{lo[k]:.17g} {hi[k]:.17g} {ax}lo {ax}hi\n")
        fh.write("\nAtoms # sphere\n\n")
        _write_rows(fh, "%d %d %.17g %.17g %.17g %.17g %.17g",
                    [ids, types, 2.0 * rad, rho, pos[:, 0], pos[:, 1], pos[:, 2]])
        fh.write("\nVelocities\n\n")
        _write_rows(fh, "%d %.17g %.17g %.17g %.17g %.17g %.17g",
                    [ids, vel[:, 0], vel[:, 1], vel[:, 2],
                     omg[:, 0], omg[:, 1], omg[:, 2]])


def input_script(params: dict, steps: int, skin: float, periodic=(True, True, True),
                 thermo_every: int = 1000, data_file: str = DATA_FILE, walls=None,
                 wall_params: dict | None = None, gravity=None, processors: str | None = None,
                 warmup_steps: int = 0, final_state: bool = False) -> str:
    """Return the LAMMPS input script text for a case.

    ``params`` comes from :func:`lammps_parameters`; ``steps`` [-];
    ``skin`` [m]; ``thermo_every`` [steps].  Non-periodic directions are
    written as ``f`` (fixed: atoms crossing them are lost, so bound them with walls).

    Optional (the defaults write the gas script unchanged): ``walls``, a list of
    ``(axis, lo, hi)`` with axis "x", "y" or "z" and lo/hi [m] (None: no wall on that side),
    written as one ``fix wall/gran hooke/history Kn Kt gamma_n gamma_t xmu 1 {axis}plane lo hi``
    per axis with ``wall_params`` from :func:`lammps_wall_parameters` (one fix per axis holds
    one wall spring per atom: a sphere touches at most one of two opposite walls);
    ``gravity`` [m/s^2] (3,) as ``fix gravity |g| vector gx gy gz``; ``processors`` (e.g.
    ``"* * 1"``: no domain cut along gravity); ``warmup_steps``: a first ``run`` whose loop
    is not the measured one (the same trajectory continues); ``final_state``: after the runs,
    ``run 0 post no`` and a line ``GRAINFLOW_FINAL ke_trans ke_rot contacts wall_contacts``
    (contacts from ``compute contact/atom`` / 2, wall contacts = atoms closer than their
    radius to a wall), then ``info memory`` (rank 0's maximum resident set size).
    """
    boundary = " ".join("p" if p else "f" for p in periodic)
    p = params
    procs = f"processors      {processors}\n" if processors else ""
    fixes = ""
    if gravity is not None:
        g = np.asarray(gravity, float)
        gmag = float(np.linalg.norm(g))
        if gmag > 0:
            gv = g / gmag
            fixes += (f"fix             gravity all gravity {gmag:.17g} vector "
                      f"{gv[0]:.17g} {gv[1]:.17g} {gv[2]:.17g}\n")
    wall_terms = []
    for axis, lo, hi in (walls or ()):
        if axis not in ("x", "y", "z"):
            raise ValueError(f"wall axis must be x, y or z, got {axis!r}")
        if wall_params is None:
            raise ValueError("walls need wall_params (lammps_wall_parameters)")
        w = wall_params
        lo_s = "NULL" if lo is None else f"{lo:.17g}"
        hi_s = "NULL" if hi is None else f"{hi:.17g}"
        fixes += (f"fix             wall_{axis} all wall/gran hooke/history {w['k_n']:.17g} "
                  f"{w['k_t']:.17g} {w['gamma_n']:.17g} {w['gamma_t']:.17g} "
                  f"{w['friction']:.17g} 1 {axis}plane {lo_s} {hi_s}\n")
        if lo is not None:
            wall_terms.append(f"({axis}-({lo:.17g})<c_rad)")
        if hi is not None:
            wall_terms.append(f"(({hi:.17g})-{axis}<c_rad)")
    runs = (f"run             {int(warmup_steps)}\n" if warmup_steps else "") + \
        f"run             {steps}\n"
    if final_state:
        runs += ("\n# final state (not timed): contacts and kinetic energies\n"
                 "compute         contacts all contact/atom\n"
                 "compute         ncontacts all reduce sum c_contacts\n")
        if wall_terms:
            runs += ("compute         rad all property/atom radius\n"
                     f"variable        wallc atom \"{'+'.join(wall_terms)}\"\n"
                     "compute         nwall all reduce sum v_wallc\n")
            nwall = "$(c_nwall:%.17g)"
            cols = "c_ket c_ker c_ncontacts c_nwall"
        else:
            nwall = "0"
            cols = "c_ket c_ker c_ncontacts"
        runs += (f"thermo_style    custom step {cols}\n"
                 "run             0 post no\n"
                 f"print           \"GRAINFLOW_FINAL $(c_ket:%.17g) $(c_ker:%.17g) "
                 f"$(c_ncontacts/2:%.17g) {nwall}\"\n"
                 "info            memory\n")
    return f"""\
# grainflow LSD model mapped to LAMMPS gran/hooke/history (units si)
# k_n = {p['k_n']:.9g} N/m, e = {p['restitution']:.9g}, mu = {p['friction']:.9g}
# k_t = {p['k_t_ratio']:.9g} k_n, eta_t = {p['eta_t_ratio']:.9g} eta_n
# m_eff = {p['m_eff']:.9g} kg, eta_n = {p['eta_n']:.9g} kg/s, t_c = {p['t_c']:.9g} s
# gamma_n = eta_n/m_eff = {p['gamma_n']:.9g} 1/s, gamma_t = {p['gamma_t']:.9g} 1/s
units           si
atom_style      sphere
atom_modify     map array
boundary        {boundary}
newton          off
comm_modify     vel yes
{procs}
read_data       {data_file}

#               style              Kn          Kt          gamma_n     gamma_t     xmu   dampflag
pair_style      gran/hooke/history {p['k_n']:.17g} {p['k_t']:.17g} {p['gamma_n']:.17g} {p['gamma_t']:.17g} {p['friction']:.17g} 1
pair_coeff      * *

neighbor        {skin:.17g} bin
neigh_modify    delay 0 every 1 check yes

fix             integrate all nve/sphere
{fixes}timestep        {p['dt']:.17g}

compute         ket all ke
compute         ker all erotate/sphere
thermo_style    custom step time c_ket c_ker cpu
thermo_modify   norm no flush yes
thermo          {thermo_every}

{runs}"""


def write_lammps_case(directory, positions, velocities, radii, density, box_lo, box_hi,
                      k_n, restitution, friction, k_t_ratio=2.0 / 7.0, eta_t_ratio=0.5,
                      dt=None, steps=1000, skin=None, periodic=(True, True, True),
                      omegas=None, thermo_every=1000, extra_meta=None, walls=None,
                      wall_law=None, gravity=None, processors=None, warmup_steps=0,
                      final_state=False) -> dict:
    """Write ``data.grainflow``, ``in.grainflow`` and ``case.json`` to ``directory``.

    Parameters
    ----------
    directory : path
        Output folder (created if missing).
    positions : (N, 3) array
        Particle centres [m].
    velocities : (N, 3) array
        Translational velocities [m/s].
    radii : float or (N,) array
        Particle radii [m].
    density : float or (N,) array
        Particle density [kg/m^3].
    box_lo, box_hi : (3,) arrays
        Box bounds [m].
    k_n : float
        Normal stiffness [N/m].
    restitution : float
        Normal restitution coefficient e [-].
    friction : float
        Coulomb friction coefficient mu [-].
    k_t_ratio : float
        k_t / k_n [-] (default 2/7).
    eta_t_ratio : float
        eta_t / eta_n [-] (default 1/2).
    dt : float, optional
        Time step [s] (default t_c/50).
    steps : int
        Number of steps to run [-].
    skin : float, optional
        Neighbour skin [m] (default 0.1 * mean diameter).
    periodic : tuple of 3 bool
        Periodicity per axis.
    omegas : (N, 3) array, optional
        Angular velocities [rad/s] (default 0).
    thermo_every : int
        Thermo output interval [steps].
    extra_meta : dict, optional
        Extra entries stored in ``case.json``.
    walls : list of (axis, lo, hi), optional
        Plane walls (``fix wall/gran``), see :func:`input_script`.
    wall_law : dict, optional
        The particle-wall LSD inputs ``k_n``, ``restitution``, ``friction`` and optionally
        ``k_t_ratio``, ``eta_t_ratio`` (mapped by :func:`lammps_wall_parameters`); default:
        the particle-particle ones.
    gravity : (3,) array, optional
        [m/s^2].
    processors : str, optional
        ``processors`` command arguments, e.g. ``"* * 1"``.
    warmup_steps : int
        Steps run before the measured ``run`` (same trajectory).
    final_state : bool
        Print the final kinetic energies and contact counts (``GRAINFLOW_FINAL``).

    Returns
    -------
    dict
        The case metadata written to ``case.json``.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    pos = np.asarray(positions, float)
    n = pos.shape[0]
    rad = np.broadcast_to(np.asarray(radii, float), (n,))
    params = lammps_parameters(rad, density, k_n, restitution, friction,
                               k_t_ratio, eta_t_ratio, dt)
    if skin is None:
        skin = 0.1 * 2.0 * float(np.mean(rad))
    write_data_file(out / DATA_FILE, pos, velocities, rad, density, box_lo, box_hi,
                    omegas=omegas, periodic=periodic)
    wall_params = None
    if walls:
        law = dict(k_n=k_n, restitution=restitution, friction=friction,
                   k_t_ratio=k_t_ratio, eta_t_ratio=eta_t_ratio)
        law.update(wall_law or {})
        wall_params = lammps_wall_parameters(rad, density, **law)
    (out / INPUT_FILE).write_text(input_script(
        params, int(steps), float(skin), periodic, thermo_every, walls=walls,
        wall_params=wall_params, gravity=gravity, processors=processors,
        warmup_steps=warmup_steps, final_state=final_state))
    lo = np.asarray(box_lo, float)
    hi = np.asarray(box_hi, float)
    volume = float(np.prod(hi - lo))
    phi = float(np.sum(4.0 / 3.0 * np.pi * rad**3) / volume)
    meta = {
        "n": int(n),
        "phi": phi,
        "steps": int(steps),
        "skin": float(skin),
        "box_lo": lo.tolist(),
        "box_hi": hi.tolist(),
        "periodic": [bool(p) for p in periodic],
        "data_file": DATA_FILE,
        "input_file": INPUT_FILE,
        **params,
    }
    if walls:
        meta["walls"] = [list(w) for w in walls]
        meta["wall"] = wall_params
    if gravity is not None:
        meta["gravity"] = [float(g) for g in gravity]
    if warmup_steps:
        meta["warmup_steps"] = int(warmup_steps)
    if extra_meta:
        meta.update(extra_meta)
    (out / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    return meta


# ---------------------------------------------------------------------------
# Standalone initial state for the benchmark case
# ---------------------------------------------------------------------------

def _rsa_positions(n, diameter, box_length, rng, batch=None):
    """Random sequential addition of n spheres in a periodic cube.

    Uses a cell grid with cell edge <= d/sqrt(3), so a cell holds at most one
    centre; candidates are tested in vectorised batches against accepted
    spheres, then against earlier candidates of the same batch.  Returns
    (n, 3) positions [m] in [0, box_length), or raises RuntimeError when the
    acceptance rate collapses (too dense for RSA).
    """
    d = float(diameter)
    L = float(box_length)
    m = int(math.floor(L / (d / math.sqrt(3.0))))
    m = max(m, 1)
    c = L / m  # cell edge, <= d/sqrt(3)
    reach = int(math.ceil(d / c))
    rng_off = np.arange(-reach, reach + 1)
    off = np.array(np.meshgrid(rng_off, rng_off, rng_off, indexing="ij")).reshape(3, -1).T
    # drop offsets whose closest approach already exceeds d
    gap = np.clip(np.abs(off) - 1, 0, None) * c
    off = off[np.sum(gap**2, axis=1) < d * d]
    grid = np.full(m**3, -1, dtype=np.int64)
    pos = np.empty((n, 3))
    count = 0
    batch = batch or max(1000, min(n, 200_000))
    d2 = d * d
    tries = 0
    while count < n:
        need = n - count
        k = int(min(batch, max(4 * need, 1000)))
        cand = rng.random((k, 3)) * L
        cell = np.minimum((cand / c).astype(np.int64), m - 1)
        ok = np.ones(k, dtype=bool)
        # 1) against already accepted spheres
        for o in off:
            nb = (cell + o) % m
            j = grid[(nb[:, 0] * m + nb[:, 1]) * m + nb[:, 2]]
            hit = j >= 0
            if not hit.any():
                continue
            idx = np.nonzero(hit & ok)[0]
            dv = cand[idx] - pos[j[idx]]
            dv -= L * np.round(dv / L)
            ok[idx[np.einsum("ij,ij->i", dv, dv) < d2]] = False
        surv = np.nonzero(ok)[0]
        # 2) among survivors: keep the lowest index per cell, then reject any
        #    survivor overlapping a lower-index survivor
        flat = (cell[surv, 0] * m + cell[surv, 1]) * m + cell[surv, 2]
        tmp_idx, first = np.unique(flat, return_index=True)  # sorted cells
        tmp_val = surv[first]  # lowest candidate index in each cell
        keep = np.zeros(len(surv), dtype=bool)
        keep[first] = True
        sc = cell[surv]
        for o in off:
            nb = (sc + o) % m
            f = (nb[:, 0] * m + nb[:, 1]) * m + nb[:, 2]
            loc = np.searchsorted(tmp_idx, f)
            loc = np.minimum(loc, len(tmp_idx) - 1)
            present = tmp_idx[loc] == f
            other = np.where(present, tmp_val[loc], -1)
            check = present & (other < surv) & keep
            idx = np.nonzero(check)[0]
            if len(idx) == 0:
                continue
            dv = cand[surv[idx]] - cand[other[idx]]
            dv -= L * np.round(dv / L)
            keep[idx[np.einsum("ij,ij->i", dv, dv) < d2]] = False
        acc = surv[keep][:need]
        pos[count:count + len(acc)] = cand[acc]
        fc = (cell[acc, 0] * m + cell[acc, 1]) * m + cell[acc, 2]
        grid[fc] = np.arange(count, count + len(acc))
        count += len(acc)
        tries += k
        if tries > 200 * n + 10_000:
            raise RuntimeError(f"RSA stalled: {count}/{n} placed after {tries} trials")
    return pos


def _lattice_positions(n, diameter, box_length, rng):
    """Jittered simple-cubic lattice of n spheres in a periodic cube.

    Spheres sit on the first n sites of an m^3 lattice (m = ceil(n^(1/3)))
    with spacing a = box_length/m, each displaced by a uniform random vector
    in [-h, h]^3 with h = 0.499 (a - d), which can never create an overlap
    (nearest lattice neighbours stay >= a - 2h > d apart along their axis).
    Requires a > d.  Returns (n, 3) positions [m].
    """
    m = int(math.ceil(n ** (1.0 / 3.0) - 1e-9))
    a = box_length / m
    if a <= diameter:
        raise ValueError("lattice spacing below diameter; phi too high for lattice")
    h = 0.499 * (a - diameter)
    sites = rng.permutation(m**3)[:n]
    ijk = np.stack(np.unravel_index(sites, (m, m, m)), axis=1).astype(float)
    pos = (ijk + 0.5) * a + rng.uniform(-h, h, size=(n, 3))
    return np.mod(pos, box_length)


def generate_benchmark_state(n, phi, seed=0, diameter=DEFAULT_DIAMETER,
                             density=DEFAULT_DENSITY, rms_speed=DEFAULT_RMS_SPEED,
                             method="auto"):
    """Initial state for the periodic-cube granular-gas benchmark.

    Parameters
    ----------
    n : int
        Number of spheres [-].
    phi : float
        Solid volume fraction [-].
    seed : int
        RNG seed.
    diameter : float
        Sphere diameter [m] (monodisperse).
    density : float
        Material density [kg/m^3].
    rms_speed : float
        Target rms of the speed |v| [m/s]; velocities are Gaussian with
        per-component std rms_speed/sqrt(3), the mean is removed (zero net
        momentum) and they are rescaled so that sqrt(<|v|^2>) = rms_speed
        exactly.  Angular velocities are zero.
    method : {"auto", "rsa", "lattice"}
        Position generator: random sequential addition (``rsa``) or jittered
        simple-cubic lattice (``lattice``).  ``auto`` uses RSA for phi <= 0.2
        and the lattice above (RSA slows down sharply toward its ~0.38 jamming
        limit).

    Returns
    -------
    dict with ``positions`` (N,3) [m], ``velocities`` (N,3) [m/s],
    ``radii`` (N,) [m], ``density`` [kg/m^3], ``box_lo``/``box_hi`` (3,) [m],
    ``method`` [str], ``seed``.
    """
    rng = np.random.default_rng(seed)
    box_length = (n * math.pi * diameter**3 / 6.0 / phi) ** (1.0 / 3.0)
    if method == "auto":
        method = "rsa" if phi <= 0.2 else "lattice"
    if method == "rsa":
        pos = _rsa_positions(n, diameter, box_length, rng)
    elif method == "lattice":
        pos = _lattice_positions(n, diameter, box_length, rng)
    else:
        raise ValueError(f"unknown method {method!r}")
    vel = rng.normal(0.0, rms_speed / math.sqrt(3.0), size=(n, 3))
    vel -= vel.mean(axis=0)
    vel *= rms_speed / math.sqrt(np.mean(np.sum(vel**2, axis=1)))
    return {
        "positions": pos,
        "velocities": vel,
        "radii": np.full(n, 0.5 * diameter),
        "density": float(density),
        "box_lo": np.zeros(3),
        "box_hi": np.full(3, box_length),
        "method": method,
        "seed": int(seed),
    }


def min_pair_distance(positions, box_length, cutoff):
    """Smallest periodic centre distance below ``cutoff`` [m] (inf if none).

    Cell-list check used to verify generated states; O(N).
    """
    pos = np.asarray(positions, float)
    L = float(box_length)
    m = max(int(L // cutoff), 1)
    c = L / m
    cell = np.minimum((pos / c).astype(np.int64), m - 1)
    flat = (cell[:, 0] * m + cell[:, 1]) * m + cell[:, 2]
    order = np.argsort(flat, kind="stable")
    sflat = flat[order]
    best = np.inf
    for o in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
        nb = (cell + o) % m
        f = (nb[:, 0] * m + nb[:, 1]) * m + nb[:, 2]
        start = np.searchsorted(sflat, f, "left")
        stop = np.searchsorted(sflat, f, "right")
        # at most a few particles per cell: loop over slot rank
        for r in range(int((stop - start).max(initial=0))):
            has = start + r < stop
            i = np.nonzero(has)[0]
            j = order[start[i] + r]
            sel = j != i
            i, j = i[sel], j[sel]
            dv = pos[i] - pos[j]
            dv -= L * np.round(dv / L)
            dd = np.sqrt(np.einsum("ij,ij->i", dv, dv))
            if dd.size:
                best = min(best, float(dd.min()))
    return best


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------

def _load_npz(path):
    """Load a grainflow state from .npz (positions, velocities, radii, density,
    box_lo, box_hi; optional omegas)."""
    z = np.load(path)
    state = {k: z[k] for k in ("positions", "velocities", "radii", "density",
                               "box_lo", "box_hi")}
    state["omegas"] = z["omegas"] if "omegas" in z.files else None
    return state


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--n", type=int, help="number of particles (generate benchmark state)")
    src.add_argument("--from-npz", type=Path, help="read grainflow state from .npz")
    ap.add_argument("--phi", type=float, default=0.3, help="solid fraction [-] (with --n)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", choices=["auto", "rsa", "lattice"], default="auto",
                    help="position generator (with --n)")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--k-n", type=float, default=DEFAULT_K_N, help="[N/m]")
    ap.add_argument("--restitution", type=float, default=DEFAULT_RESTITUTION)
    ap.add_argument("--friction", type=float, default=DEFAULT_FRICTION)
    ap.add_argument("--k-t-ratio", type=float, default=2.0 / 7.0)
    ap.add_argument("--eta-t-ratio", type=float, default=0.5)
    ap.add_argument("--dt", type=float, default=None, help="[s], default t_c/50")
    ap.add_argument("--skin", type=float, default=None, help="[m], default 0.1 d")
    ap.add_argument("--thermo", type=int, default=1000, help="thermo interval [steps]")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    extra = {}
    if args.n is not None:
        state = generate_benchmark_state(args.n, args.phi, args.seed, method=args.method)
        extra = {"generator": state["method"], "seed": args.seed,
                 "rms_speed": DEFAULT_RMS_SPEED}
        omegas = None
    else:
        state = _load_npz(args.from_npz)
        omegas = state["omegas"]
        extra = {"generator": f"npz:{args.from_npz}"}
    t_gen = time.perf_counter() - t0
    meta = write_lammps_case(
        args.out, state["positions"], state["velocities"], state["radii"],
        state["density"], state["box_lo"], state["box_hi"], args.k_n,
        args.restitution, args.friction, args.k_t_ratio, args.eta_t_ratio,
        args.dt, args.steps, args.skin, omegas=omegas, thermo_every=args.thermo,
        extra_meta=extra)
    t_all = time.perf_counter() - t0
    print(f"wrote {args.out}: N={meta['n']} phi={meta['phi']:.4f} steps={meta['steps']} "
          f"dt={meta['dt']:.4g} s t_c={meta['t_c']:.4g} s gamma_n={meta['gamma_n']:.6g} 1/s "
          f"(generate {t_gen:.1f} s, total {t_all:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
