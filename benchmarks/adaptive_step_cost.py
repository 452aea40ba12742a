"""Wall time of one adaptive step against one fixed symplectic-Euler step at the same dt.

    python benchmarks/adaptive_step_cost.py [--steps 200] [--repeat 3] [--json]

The adaptive integrator runs with ``adaptive=False`` (dt held at the fixed scheme's
t_c / 50, every try accepted, one force evaluation per step with force reuse), so the ratio
is the per-step overhead of the scheme alone: predictor, corrector, spring extrapolation,
bookkeeping, and the neighbour checks at the predicted state. Cases: a frictionless periodic
gas (phi = 0.1, N = 1,000 and 20,000) and a frictional (mu = 0.3) box with plane walls in z and
gravity (phi = 0.3, N = 20,000). Each timing is the best of ``--repeat`` runs of ``--steps``
steps after 20 warm-up steps; both schemes start from the same state in the same process.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.integrators.adaptive import AdaptiveIntegrator

RADIUS = 0.5e-3      # [m]


def install(sim, integrator):
    """Install ``integrator`` as the scheme of ``sim``; returns it."""
    sim.integrator = integrator
    return integrator


def _build(n, phi, frictional, threads):
    length = (n * 4.0 / 3.0 * np.pi * RADIUS ** 3 / phi) ** (1.0 / 3.0)
    periodic = (True, True, not frictional)
    x = random_fill((0,) * 3, (length,) * 3, np.full(n, RADIUS), periodic=periodic, seed=1)
    v = gaussian_velocities(n, 1.0, seed=2)
    p = gf.LinearSpringDashpot(k_n=1e3, restitution=0.8, friction=0.3 if frictional else 0.0)
    walls = ([gf.PlaneWall((0, 0, 0), (0, 0, 1.0)), gf.PlaneWall((0, 0, length), (0, 0, -1.0))]
             if frictional else [])
    sim = gf.Simulation(gf.Domain((0,) * 3, (length,) * 3, periodic), [gf.Material("g", 2500.0)],
                        gf.ContactModel(p, p), walls=walls, threads=threads,
                        gravity=(0, 0, -9.81) if frictional else (0, 0, 0))
    sim.add_particles(x, RADIUS, velocities=v)
    return sim


def _time(n, phi, frictional, threads, steps, repeat):
    best = {"fixed": np.inf, "adaptive": np.inf}
    rebuilds = {}
    for _ in range(repeat):
        sim = _build(n, phi, frictional, threads)
        dt = sim.dt
        sim.run(steps=20, dt=dt)
        r0 = sim.neighbors.rebuilds
        t0 = time.perf_counter()
        sim.run(steps=steps, dt=dt)
        best["fixed"] = min(best["fixed"], time.perf_counter() - t0)
        rebuilds["fixed"] = sim.neighbors.rebuilds - r0
        sim = _build(n, phi, frictional, threads)
        install(sim, AdaptiveIntegrator(dt=dt, adaptive=False))
        sim.run(steps=20)
        r0 = sim.neighbors.rebuilds
        t0 = time.perf_counter()
        sim.run(steps=steps)
        best["adaptive"] = min(best["adaptive"], time.perf_counter() - t0)
        rebuilds["adaptive"] = sim.neighbors.rebuilds - r0
    return {"n": n, "phi": phi, "frictional": frictional, "steps": steps,
            "fixed_ms_per_step": 1e3 * best["fixed"] / steps,
            "adaptive_ms_per_step": 1e3 * best["adaptive"] / steps,
            "cost_ratio": best["adaptive"] / best["fixed"],
            "rebuilds_fixed": rebuilds["fixed"], "rebuilds_adaptive": rebuilds["adaptive"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    _time(500, 0.1, True, a.threads, 5, 1)                     # JIT warm-up
    _time(500, 0.1, False, a.threads, 5, 1)
    rows = [_time(1000, 0.1, False, a.threads, a.steps, a.repeat),
            _time(20000, 0.1, False, a.threads, a.steps, a.repeat),
            _time(20000, 0.3, True, a.threads, a.steps, a.repeat)]
    out = {"threads": a.threads, "cases": rows}
    if a.json:
        print(json.dumps(out))
    else:
        for r in rows:
            print(f"N={r['n']:6d} phi={r['phi']} frictional={r['frictional']}: fixed "
                  f"{r['fixed_ms_per_step']:.3f} ms/step, adaptive {r['adaptive_ms_per_step']:.3f}"
                  f" ms/step, ratio {r['cost_ratio']:.2f} (rebuilds {r['rebuilds_fixed']} / "
                  f"{r['rebuilds_adaptive']})")
    return out


if __name__ == "__main__":
    main()
