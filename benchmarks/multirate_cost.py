"""Wall time per simulated time of the multirate scheme against fixed Euler on a frictional
gas (the cooling-gas set-up of issue 14: LSD e = 0.8, mu = 0.3, periodic cube, random fill,
Gaussian velocities), same dt (t_c / 50), same machine, same run.

    python benchmarks/multirate_cost.py [--n 10000] [--phi 0.05 0.1] [--threads 1 2]
                                        [--substeps 10 25] [--steps 1000] [--json FILE]

Inside contacts the multirate scheme is fixed Euler at the same dt, and a contact starts on
the same fixed-step grid, so at the same dt its collision error is fixed Euler's (issue 14's
"equal error" holds by construction, apart from redos, which are counted); this measures the
cost. Each row: the best of ``--repeats`` timed runs of ``--steps`` fixed steps' worth of
simulated time after a warm-up (JIT compiled, the gas mixed for 200 steps), wall seconds, the
speed-up, the mean active fraction, coarse steps, redos and particle updates per fixed step.
Run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.integrators.multirate import MultirateIntegrator

RADIUS = 0.5e-3


def gas(n: int, phi: float, threads: int, integrator=None, seed: int = 1):
    length = (n * 4.0 / 3.0 * math.pi * RADIUS ** 3 / phi) ** (1.0 / 3.0)
    law = gf.LinearSpringDashpot(k_n=1e4, restitution=0.8, friction=0.3)
    sim = gf.Simulation(gf.Domain((0.0,) * 3, (length,) * 3, (True,) * 3),
                        [gf.Material("glass", 2500.0)], gf.ContactModel(law, law),
                        threads=threads, integrator=integrator)
    x = random_fill((0.0,) * 3, (length,) * 3, np.full(n, RADIUS), periodic=(True,) * 3,
                    seed=seed)
    sim.add_particles(x, RADIUS, velocities=gaussian_velocities(n, 0.5, seed=seed + 1))
    return sim


def timed(n, phi, threads, substeps, steps, repeats):
    best = math.inf
    diag = {}
    for _ in range(repeats):
        integ = MultirateIntegrator(substeps=substeps) if substeps else None
        sim = gas(n, phi, threads, integ)
        sim.run(time=200 * sim.dt)
        if integ is not None:
            c0, f0, u0 = integ.coarse_steps, integ.fine_steps, integ.particle_updates
            a0 = integ.active_sum
        t0 = time.perf_counter()
        sim.run(time=steps * sim.dt)
        wall = time.perf_counter() - t0
        if wall < best:
            best = wall
            if integ is not None:
                coarse = integ.coarse_steps - c0
                diag = {"coarse_steps": coarse, "fine_steps": integ.fine_steps - f0,
                        "redos": integ.redos,
                        "active_fraction": (integ.active_sum - a0) / max(coarse, 1),
                        "updates_per_fixed_step": (integ.particle_updates - u0) / (steps * n)}
    return best, diag


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--phi", type=float, nargs="+", default=[0.05, 0.1])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--substeps", type=int, nargs="+", default=[10, 25])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = []
    gas(200, 0.1, 1, MultirateIntegrator()).run(time=1e-4)            # JIT warm-up
    for threads in a.threads:
        for phi in a.phi:
            euler, _ = timed(a.n, phi, threads, None, a.steps, a.repeats)
            for sub in a.substeps:
                wall, diag = timed(a.n, phi, threads, sub, a.steps, a.repeats)
                row = {"n": a.n, "phi": phi, "threads": threads, "substeps": sub,
                       "euler_s": euler, "multirate_s": wall, "speedup": euler / wall, **diag}
                rows.append(row)
                print(f"N={a.n} phi={phi} threads={threads} substeps={sub}: Euler "
                      f"{euler:.3f} s, multirate {wall:.3f} s, speed-up {euler / wall:.2f}, "
                      f"active {diag['active_fraction']:.3f}, redos {diag['redos']}, "
                      f"updates per fixed step {diag['updates_per_fixed_step']:.3f}",
                      flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"command": "python benchmarks/multirate_cost.py " + " ".join(
                argv or __import__("sys").argv[1:]), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
