"""Physics sanity checks of the LAMMPS mapping written by ``write_lammps_case.py``.

1. Head-on binary collision: measured normal restitution vs the requested e.
2. Oblique binary collision in the gross-sliding regime: ratio of tangential
   to normal impulse vs mu (LAMMPS caps |F_t| by mu |F_n,total|, so a slightly
   larger ratio is expected because the dashpot makes F_n briefly attractive).
3. A sphere hitting a plane wall (``fix wall/gran``, m_eff = m), head-on and sliding:
   restitution, contact time and |F_t|/|F_n| as for the pair.
4. Frictionless (mu = 0) homogeneous cooling of a granular gas vs Haff's law
   T(t) = T0 / (1 + t/t0)^2, 1/t0 = (1 - e^2) omega_E(T0) / 6, with the Enskog
   collision frequency omega_E = 24 phi g0 / d * sqrt(T/(pi m)), T = m <v_x^2>
   and Carnahan-Starling g0 = (1 - phi/2) / (1 - phi)^3.

Run: ``python benchmarks/lammps/sanity_checks.py [--workdir /tmp/grainflow_lammps_sanity]``.
Prints a JSON summary; ``--json FILE`` also writes it.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import write_lammps_case as wlc  # noqa: E402
from run_lammps import find_lmp, parse_log  # noqa: E402

D = wlc.DEFAULT_DIAMETER
RHO = wlc.DEFAULT_DENSITY
K_N = wlc.DEFAULT_K_N
E = wlc.DEFAULT_RESTITUTION
MU = wlc.DEFAULT_FRICTION


def _run(case_dir: Path, replace_thermo: str | None = None) -> str:
    """Run LAMMPS serially in ``case_dir``; optionally replace the thermo_style line."""
    inp = case_dir / wlc.INPUT_FILE
    if replace_thermo is not None:
        txt = re.sub(r"^thermo_style.*$", replace_thermo, inp.read_text(), flags=re.M)
        inp.write_text(txt)
    proc = subprocess.run([find_lmp(), "-in", wlc.INPUT_FILE, "-log", "none", "-nocite"],
                          cwd=case_dir, capture_output=True, text=True, check=True)
    return proc.stdout


def binary_collision(workdir: Path, v_n: float, v_t: float, friction: float) -> dict:
    """Collide two equal spheres (initially 1.01 d apart along x) with approach
    speed v_n [m/s] along x and relative tangential speed v_t [m/s] along y.

    Thermo is written every step with the centre offset and the force on
    sphere 1, so normal/tangential forces are evaluated in the instantaneous
    contact frame.  Returns the restitution from the pre/post relative
    velocity projected on the line of centres at separation, the ratio
    |F_t|/|F_n| over the contact steps and the impulse ratio J_t/J_n.
    """
    L = 20 * D
    pos = np.array([[L / 2 - 0.505 * D, L / 2, L / 2], [L / 2 + 0.505 * D, L / 2, L / 2]])
    vel = np.array([[v_n / 2, v_t / 2, 0.0], [-v_n / 2, -v_t / 2, 0.0]])
    case = workdir / f"binary_vn{v_n:g}_vt{v_t:g}_mu{friction:g}"
    steps = 300
    meta = wlc.write_lammps_case(case, pos, vel, D / 2, RHO, np.zeros(3), np.full(3, L),
                                 K_N, E, friction, steps=steps, thermo_every=1)
    inp = case / wlc.INPUT_FILE
    defs = "".join(f"variable        {name} equal {expr}\n" for name, expr in [
        ("rx", "x[1]-x[2]"), ("ry", "y[1]-y[2]"), ("rz", "z[1]-z[2]"),
        ("vx", "vx[1]-vx[2]"), ("vy", "vy[1]-vy[2]"), ("vz", "vz[1]-vz[2]"),
        ("fx", "fx[1]"), ("fy", "fy[1]"), ("fz", "fz[1]")])
    inp.write_text(inp.read_text().replace("compute         ket all ke",
                                           defs + "compute         ket all ke"))
    out = _run(case, "thermo_style    custom step v_rx v_ry v_rz v_vx v_vy v_vz "
                     "v_fx v_fy v_fz c_ket c_ker")
    a = np.array(parse_log(out)["thermo"])
    r, v, f = a[:, 1:4], a[:, 4:7], a[:, 7:10]
    dist = np.linalg.norm(r, axis=1)
    nrm = r / dist[:, None]
    fn = np.einsum("ij,ij->i", f, nrm)  # > 0 repulsive on sphere 1
    ft = np.linalg.norm(f - fn[:, None] * nrm, axis=1)
    contact = dist < D
    i0, i1 = np.nonzero(contact)[0][[0, -1]]
    vn_before = -float(v[i0 - 1] @ nrm[i0 - 1])  # approach speed
    vn_after = float(v[i1 + 1] @ nrm[i1 + 1])  # separation speed
    ratio = ft[contact] / np.abs(fn[contact])
    dt = meta["dt"]
    return {"v_n": v_n, "v_t": v_t, "mu": friction, "dt": dt, "t_c": meta["t_c"],
            "contact_steps": int(contact.sum()),
            "contact_time_s": float(contact.sum() * dt),
            "restitution_measured": vn_after / vn_before, "restitution_target": E,
            "ft_over_abs_fn_min": float(ratio.min()), "ft_over_abs_fn_max": float(ratio.max()),
            "frac_steps_sliding": float(np.mean(np.abs(ratio - friction) < 1e-6 * friction))
            if friction > 0 else None,
            "impulse_ratio_t_over_n": float(ft[contact].sum() / fn[contact].sum()),
            "attractive_fn_steps": int(np.sum(fn[contact] < 0)),
            "rot_energy_after_J": float(a[-1, -1])}


def wall_collision(workdir: Path, v_n: float, v_t: float, friction: float) -> dict:
    """One sphere hitting the plane wall z = 0 (``fix wall/gran hooke/history`` with the
    particle-wall mapping of ``lammps_wall_parameters``: m_eff = m) with normal speed v_n and
    tangential speed v_t [m/s] along x. Returns the measured normal restitution, the contact
    time against the analytic t_c(m_eff = m) and |F_t|/|F_n| over the contact steps."""
    L = 20 * D
    pos = np.array([[L / 2, L / 2, 0.505 * D]])
    vel = np.array([[v_t, 0.0, -v_n]])
    case = workdir / f"wall_vn{v_n:g}_vt{v_t:g}_mu{friction:g}"
    steps = 300
    meta = wlc.write_lammps_case(case, pos, vel, D / 2, RHO, np.zeros(3), np.full(3, L),
                                 K_N, E, friction, steps=steps, thermo_every=1,
                                 periodic=(True, True, False), walls=[("z", 0.0, L)])
    inp = case / wlc.INPUT_FILE
    defs = "".join(f"variable        {name} equal {expr}\n" for name, expr in [
        ("z1", "z[1]"), ("vx1", "vx[1]"), ("vz1", "vz[1]"), ("fx1", "fx[1]"),
        ("fz1", "fz[1]")])
    inp.write_text(inp.read_text().replace("compute         ket all ke",
                                           defs + "compute         ket all ke"))
    out = _run(case, "thermo_style    custom step v_z1 v_vx1 v_vz1 v_fx1 v_fz1 c_ket c_ker")
    a = np.array(parse_log(out)["thermo"])
    z, vz, fx, fz = a[:, 1], a[:, 3], a[:, 4], a[:, 5]
    contact = z < D / 2
    i0, i1 = np.nonzero(contact)[0][[0, -1]]
    ratio = np.abs(fx[contact]) / np.abs(fz[contact])
    w = meta["wall"]
    return {"v_n": v_n, "v_t": v_t, "mu": friction, "dt": meta["dt"],
            "gamma_n_wall": w["gamma_n"], "gamma_n_pair": meta["gamma_n"],
            "t_c_wall": w["t_c"], "contact_time_s": float(contact.sum() * meta["dt"]),
            "restitution_measured": float(vz[i1 + 1] / -vz[i0 - 1]),
            "restitution_target": E,
            "ft_over_abs_fn_max": float(ratio.max()),
            "frac_steps_sliding": float(np.mean(np.abs(ratio - friction) < 1e-6 * friction))
            if friction > 0 else None}


def haff_cooling(workdir: Path, n: int = 10000, phi: float = 0.1, steps: int = 40000,
                 seed: int = 3) -> dict:
    """Frictionless cooling gas vs Haff's law; returns KE(t) and the prediction."""
    st = wlc.generate_benchmark_state(n, phi, seed, method="rsa")
    case = workdir / f"haff_n{n}_phi{phi:g}"
    meta = wlc.write_lammps_case(case, st["positions"], st["velocities"], st["radii"],
                                 st["density"], st["box_lo"], st["box_hi"], K_N, E, 0.0,
                                 steps=steps, thermo_every=steps // 10)
    rows = np.array(parse_log(_run(case))["thermo"])
    t, ke = rows[:, 1], rows[:, 2]
    m = float(wlc.sphere_mass(D / 2, RHO))
    T0 = 2.0 * ke[0] / (3.0 * n)  # m <v_x^2> [J]
    g0 = (1 - phi / 2) / (1 - phi) ** 3
    omega0 = 24 * phi * g0 / D * math.sqrt(T0 / (math.pi * m))
    inv_t0 = (1 - E**2) * omega0 / 6
    pred = ke[0] / (1 + t * inv_t0) ** 2
    return {"n": n, "phi": phi, "steps": steps, "dt": meta["dt"], "mu": 0.0,
            "enskog_collision_frequency_1_per_s": omega0, "haff_t0_s": 1 / inv_t0,
            "time_s": t.tolist(), "ke_J": ke.tolist(), "ke_haff_J": pred.tolist(),
            "ke_over_haff_last": float(ke[-1] / pred[-1])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/grainflow_lammps_sanity"))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    args.workdir.mkdir(parents=True, exist_ok=True)
    res = {
        "head_on": binary_collision(args.workdir, 1.0, 0.0, MU),
        "oblique_sliding": binary_collision(args.workdir, 1.0, 3.0, MU),
        "wall_head_on": wall_collision(args.workdir, 1.0, 0.0, MU),
        "wall_oblique_sliding": wall_collision(args.workdir, 1.0, 3.0, MU),
        "haff_frictionless": haff_cooling(args.workdir),
    }
    txt = json.dumps(res, indent=1)
    print(txt)
    if args.json:
        args.json.write_text(txt + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
