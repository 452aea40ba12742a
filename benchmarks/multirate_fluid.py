"""Wall time of the multirate scheme against fixed Euler with a gas (CFD-DEM): the periodic
gas-solid suspension of tests/validation/test_cfddem.py scaled up (no gravity, spheres of
0.8 mm, 1500 kg/m^3, phi 0.03, random velocities about a 0.3 m/s drift through gas at rest,
Gidaspow drag, 4^3 cells per 12 mm, the default AMG pressure solve), the same fluid steps, same dt, same machine, same run.

    python benchmarks/multirate_fluid.py [--n 3000] [--fluid-steps 40] [--substeps 10 25 50]
                                         [--repeats 3] [--json FILE]

Each row: the best of ``--repeats`` timed runs of ``--fluid-steps`` fluid steps after a warm-up
(JIT compiled), wall seconds, the speed-up against fixed Euler, the mean active fraction, coarse
steps and redos, the largest drift of total momentum (gas + particles - the pending gap)
relative to the particles' momentum scale. Run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

import grainflow as gf
from grainflow.fluid.coupling import FluidCoupling
from grainflow.geometry.fill import random_fill
from grainflow.integrators.multirate import MultirateIntegrator

RADIUS = 0.4e-3
PHI = 0.03


def suspension(n: int, threads: int, integrator=None, seed: int = 3) -> gf.Simulation:
    side = (n * 4.0 / 3.0 * math.pi * RADIUS ** 3 / PHI) ** (1.0 / 3.0)
    cells = max(2, int(round(4 * side / 0.012)))
    mat = gf.Material("p", 1500.0)
    law = gf.LinearSpringDashpot(k_n=50.0, restitution=0.8, friction=0.3)
    dom = gf.Domain((0, 0, 0), (side,) * 3, (True, True, True))
    fluid = FluidCoupling(cells=[cells] * 3, density=1.2, viscosity=1.8e-5, drag="gidaspow",
                          dt_max=2e-4)      # the default pressure solver (amg)
    sim = gf.Simulation(dom, [mat], gf.ContactModel(law), threads=threads, fluid=fluid,
                        ordering=None, integrator=integrator)
    r = np.full(n, RADIUS)
    x = random_fill((0, 0, 0), (side,) * 3, r, periodic=(True, True, True), seed=seed)
    rng = np.random.default_rng(seed)
    sim.add_particles(x, r, velocities=rng.normal(0, 0.2, (n, 3)) + [0.3, 0.0, 0.0])
    return sim


def momentum(sim) -> np.ndarray:
    st = sim.state
    return (sim.fluid.gas.momentum() + (st.mass[:, None] * st.v).sum(axis=0)
            - sim.fluid.momentum_gap(sim))


def one(n, threads, substeps, fluid_steps):
    integ = MultirateIntegrator(substeps=substeps) if substeps else None
    sim = suspension(n, threads, integ)
    for _ in range(3):                       # warm-up: JIT and the first fluid steps
        sim.fluid.step(sim, math.inf)
    scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
    start = momentum(sim)
    t0 = time.perf_counter()
    for _ in range(fluid_steps):
        sim.fluid.step(sim, math.inf)
    wall = time.perf_counter() - t0
    row = {"substeps": substeps, "wall": wall, "particle_steps": sim.step_count,
           "drift": float(np.abs(momentum(sim) - start).max() / scale)}
    if integ is not None:
        d = integ.diagnostics()
        row.update(active_fraction=d["active_fraction"], coarse_steps=d["coarse_steps"],
                   redos=d["redos"])
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fluid-steps", type=int, default=40)
    ap.add_argument("--substeps", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    schemes = [0] + list(a.substeps)
    best = {}
    for _ in range(a.repeats):               # interleaved rounds: the machine's drift is shared
        for s in schemes:
            row = one(a.n, a.threads, s, a.fluid_steps)
            if s not in best or row["wall"] < best[s]["wall"]:
                best[s] = row
    base = best[0]["wall"]
    for s in schemes:
        r = best[s]
        r["speedup"] = base / r["wall"]
        name = "fixed Euler" if s == 0 else f"multirate {s}"
        extra = (f", active {r['active_fraction']:.3f}, coarse {r['coarse_steps']}, "
                 f"redos {r['redos']}") if s else ""
        print(f"{name:14s} {r['wall']:7.3f} s  {r['speedup']:5.2f}x  momentum drift "
              f"{r['drift']:.1e}{extra}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"n": a.n, "threads": a.threads, "fluid_steps": a.fluid_steps,
                       "rows": [best[s] for s in schemes]}, f, indent=1)


if __name__ == "__main__":
    main()
