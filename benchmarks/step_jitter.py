"""How noisy is the wall time of one step on this machine? (the noise ``auto`` must rank through)

Runs the throughput HCS box with a fixed ordering and times every step. Prints the median
plain (no-rebuild) step [ms], its median absolute deviation relative to the median, the share
of steps more than 20 % and 50 % above the median, the median excess of a rebuild step [ms],
and the median of each block of ``--block`` plain steps over the overall median (drift).

    python benchmarks/step_jitter.py --n 100000 --phi 0.3 --threads 1 --steps 800
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from grainflow.cases.throughput import build, initial_state
from grainflow.ordering import ReorderPolicy, install


def measure(n: int, phi: float, threads: int, steps: int, method: str = "cell",
            every: int = 1, block: int = 100, seed: int = 1) -> dict:
    sim = build(n, phi, threads, seed, state=initial_state(n, phi, seed))
    install(sim, ReorderPolicy(method, every_rebuilds=every))
    sim.run(steps=20, dt=sim.dt)
    t = np.empty(steps)
    rebuilt = np.zeros(steps, dtype=bool)
    for k in range(steps):
        r0 = sim.neighbors.rebuilds
        t0 = time.perf_counter()
        sim.step(sim.dt)
        t[k] = time.perf_counter() - t0
        rebuilt[k] = sim.neighbors.rebuilds > r0
    plain = t[~rebuilt]
    med = float(np.median(plain))
    blocks = [float(np.median(plain[i:i + block]) / med)
              for i in range(0, plain.size - block + 1, block)]
    return {"n": n, "phi": phi, "threads": threads, "steps": steps, "method": method,
            "every_rebuilds": every, "median_step_ms": 1e3 * med,
            "mad_over_median": float(np.median(np.abs(plain - med)) / med),
            "share_above_1.2": float((plain > 1.2 * med).mean()),
            "share_above_1.5": float((plain > 1.5 * med).mean()),
            "rebuild_excess_ms": (1e3 * (float(np.median(t[rebuilt])) - med)
                                  if rebuilt.any() else None),
            "steps_per_rebuild": steps / max(1, int(rebuilt.sum())),
            "block_median_over_median": blocks}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--phi", type=float, default=0.3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--method", default="cell")
    ap.add_argument("--every", type=int, default=1, help="reorder every N rebuilds")
    ap.add_argument("--block", type=int, default=100)
    a = ap.parse_args(argv)
    print(json.dumps(measure(a.n, a.phi, a.threads, a.steps, a.method, a.every, a.block),
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
