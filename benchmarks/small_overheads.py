"""Python costs around the steps that small systems pay per call (engine issue 12, twelfth
session): a neighbour build of the two-particle binary case, the Ctrl-C guard around a run of
steps, the packed-row offsets at 1e5 particles, the collision times of a new run.

    python benchmarks/small_overheads.py [--repeats 2000]

Each figure is the mean of ``--repeats`` calls after a warm-up, in microseconds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import adaptive as A  # noqa: E402
from grainflow.neighbors.verlet import row_starts  # noqa: E402
from grainflow.simulation import _interrupts_held  # noqa: E402


def _mean_us(fn, repeats):
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats * 1e6


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2000)
    a = ap.parse_args(argv)
    sim = A._binary_sim(0.9, 1e-3, 50, None)
    sim.run(time=1e-5)

    def guard():
        with _interrupts_held():
            pass

    counts = np.random.default_rng(1).integers(0, 12, 100_000).astype(np.int32)
    out = {"load_before": os.getloadavg()[0],
           "rebuild_two_particles_us": _mean_us(lambda: sim.backend.rebuild(sim.system),
                                                a.repeats),
           "interrupt_guard_us": _mean_us(guard, a.repeats),
           "row_starts_1e5_us": _mean_us(lambda: row_starts(counts), max(1, a.repeats // 10)),
           "collision_times_us": _mean_us(sim.collision_times, a.repeats)}
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
