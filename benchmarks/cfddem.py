"""Cost of a CFD-DEM run by phase (issue 13): the Müller bubbling bed (grainflow.cases.muller)
from its settled bed, run for ``--time`` seconds after a warm-up, with the fluid steps' phase
timers (FluidCoupling.timings, GasSolver.timings, PressureSolver.timings).

    python benchmarks/cfddem.py --case muller --time 0.5 --threads 2 --json out.json
    python benchmarks/cfddem.py --case muller --time 0.3 --orderings none cell morton morton-kdtree
    python benchmarks/cfddem.py --time 0.3 --schemes euler multirate adaptive

Prints, per ordering: wall time per fluid step by phase (deposit + filter, drag, gas predictor,
Poisson set-up / hierarchy / solve and iterations, correction, interpolation of the frozen
force), particle sub-steps per fluid step and their time, the fluid share of the run
(everything but the particle sub-steps; target <= 20 %), the neighbour-list builds and the
load average. The settled bed is cached in the temp directory (its settling is not timed) and
its particles are put in memory in a random order (the settling run left them sorted), so that
`none` is the unsorted case. Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np

SAMPLE = 0.01
"""[s] between the samples of the bed's observables (pressure drop, mean height)."""


def settled_bed(threads: int) -> dict:
    from grainflow.cases import muller
    path = os.path.join(tempfile.gettempdir(), "grainflow_bench_cache", "muller_bed.npz")
    if os.path.exists(path):
        d = dict(np.load(path))
        return {k: (float(v) if v.ndim == 0 else v) for k, v in d.items()}
    bed = muller.settle(threads)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path, **bed)
    return bed


def run(ordering: str, seconds: float, warm: float, threads: int, bed: dict,
        scheme: str = "euler") -> dict:
    from grainflow.cases import muller
    gas = muller.fluid()
    sim = muller.simulation(threads, gas, ordering=None if ordering == "none" else ordering)
    order = np.random.default_rng(7).permutation(muller.COUNT)     # memory order: random
    sim.add_particles(bed["x"][order], np.full(muller.COUNT, 0.5 * muller.DIAMETER),
                      velocities=bed["v"][order])
    muller.apply_fluid_scheme(sim, scheme)
    sim.advance_to(warm)
    for timers in (gas.timings, gas.gas.timings, gas.gas.solver.timings):
        for k in timers:
            timers[k] = 0.0
    steps0, sub0, it0 = gas.steps, gas.sub_steps, gas.gas.solver.iterations
    builds0 = sim.neighbors.rebuilds
    load = os.getloadavg()[0]
    started = time.perf_counter()
    dp, height, t = [], [], warm
    while t < warm + seconds - 1e-9:            # the bed's observables every SAMPLE s
        t = min(warm + seconds, t + SAMPLE)
        sim.advance_to(t)
        dp.append(gas.bed_pressure_drop())
        height.append(float(sim.state.x[:, 1].mean()))
    wall = time.perf_counter() - started
    n = gas.steps - steps0
    fluid_time = wall - gas.timings["particles"]
    per_step = {k: 1e3 * v / n for k, v in gas.timings.items()}
    per_step.update({f"gas_{k}": 1e3 * v / n for k, v in gas.gas.timings.items()})
    per_step.update({f"poisson_{k}": 1e3 * v / n for k, v in gas.gas.solver.timings.items()})
    diagnostics = sim.integrator.diagnostics() if hasattr(sim.integrator, "diagnostics") else {}
    return {"ordering": ordering, "scheme": scheme, "wall_s": wall, "fluid_steps": n,
            "dp_over_weight_mean": (float(np.mean(dp)) - muller.GAS_DENSITY * muller.GRAVITY
                                    * muller.HEIGHT) / muller.weight_per_area(),
            "mean_height_over_settled": float(np.mean(height)) / bed["mean_height"],
            "particle_steps": sim.step_count, "integrator": {
                k: v for k, v in diagnostics.items() if isinstance(v, (int, float))},
            "sub_steps_per_fluid_step": (gas.sub_steps - sub0) / n,
            "poisson_iterations_per_step": (gas.gas.solver.iterations - it0) / n,
            "ms_per_fluid_step": per_step, "fluid_share": fluid_time / wall,
            "particle_steps_per_s": muller.COUNT * (gas.sub_steps - sub0)
            / gas.timings["particles"], "neighbor_builds": sim.neighbors.rebuilds - builds0,
            "load_before": load, "load_after": os.getloadavg()[0], "threads": threads,
            "simulated_s": seconds, "warm_up_s": warm}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="muller", choices=["muller"])
    ap.add_argument("--time", type=float, default=0.5, help="simulated seconds timed")
    ap.add_argument("--warm", type=float, default=0.05, help="simulated seconds before")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--orderings", nargs="+", default=["cell"],
                    choices=["none", "cell", "morton", "morton-kdtree"])
    ap.add_argument("--schemes", nargs="+", default=["euler"],
                    choices=["euler", "multirate", "adaptive"],
                    help="time-stepping schemes (each with every ordering; muller."
                         "apply_fluid_scheme: their defaults)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    bed = settled_bed(args.threads)
    rows = []
    for scheme in args.schemes:
        for ordering in args.orderings:
            rows.append(report(run(ordering, args.time, args.warm, args.threads, bed, scheme)))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"command": "python benchmarks/cfddem.py " + " ".join(
                f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}"
                for k, v in vars(args).items() if v is not None and k != "json"),
                "rows": rows}, fh, indent=1)


def report(r: dict) -> dict:
    """Print one run's line (and return it)."""
    ordering = f"{r['scheme']}/{r['ordering']}"
    ms = r["ms_per_fluid_step"]
    print(f"{ordering:20s} wall {r['wall_s']:.1f} s, {r['fluid_steps']} fluid steps, "
          f"{r['sub_steps_per_fluid_step']:.1f} sub-steps each, fluid share "
          f"{100 * r['fluid_share']:.1f} %, {r['particle_steps_per_s']:.3g} particle-steps/s"
          f" in the sub-steps, {r['neighbor_builds']} list builds, load "
          f"{r['load_before']:.2f} -> {r['load_after']:.2f}")
    print("    ms per fluid step: " + ", ".join(f"{k} {v:.2f}" for k, v in ms.items())
          + f"; Poisson iterations {r['poisson_iterations_per_step']:.1f}")
    print(f"    dp / (W/A) {r['dp_over_weight_mean']:.4f}, mean height / settled "
          f"{r['mean_height_over_settled']:.4f}, particle steps {r['particle_steps']}, "
          + ", ".join(f"{k} {v:.4g}" for k, v in r["integrator"].items()))
    return r


if __name__ == "__main__":
    main()
