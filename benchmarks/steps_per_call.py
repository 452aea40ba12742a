"""What taking the steps between events in one compiled call saves: ``Simulation.run`` with
``steps_per_call = 1`` (one backend call per step, the engine before this option) against the
default, on the same state, in interleaved best-of rounds.

    python benchmarks/steps_per_call.py --cases builtin hcs gas --threads 1 2

Cases: the built-in case from its initial state (2,000 spheres, cell reordering, its walls and
gravity), the validation case "hcs" (6,000 frictionless spheres at phi = 0.05, very stiff
contacts: grainflow.cases.hcs.build) and the frictional gas of benchmarks/workloads.py at
N = 1e4, phi = 0.3. Both runs of a case start from the same state and take the same steps
(bitwise the same results: tests/unit/test_steps_per_call.py); the worker chooser runs as by
default. Prints microseconds per step and their ratio. Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import workloads as wl  # noqa: E402


def build(case: str, threads: int):
    if case == "builtin":
        return wl.builtin_simulation(threads)
    if case == "hcs":
        from grainflow.cases import hcs
        return hcs.build(6000, 0.05, 0.8, threads=threads)
    return wl.gas_simulation(wl.gas_state(10000, 0.3), 0.3, threads)


def compare(case: str, threads: int, steps: int, rounds: int, warm: int = 300) -> dict:
    sims = {}
    for per_call in (1, None):
        sim = build(case, threads)
        if per_call is not None:
            sim.steps_per_call = per_call
        sim.run(steps=warm)
        sims["one per step" if per_call else "default"] = sim
    best = {name: float("inf") for name in sims}
    for _ in range(rounds):
        for name, sim in sims.items():
            t0 = time.perf_counter()
            sim.run(steps=steps)
            best[name] = min(best[name], (time.perf_counter() - t0) / steps * 1e6)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", choices=("builtin", "hcs", "gas"),
                    default=["builtin", "hcs", "gas"])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=2000, help="steps per round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()}", flush=True)
    for case in args.cases:
        for threads in args.threads:
            b = compare(case, threads, args.steps, args.rounds)
            one, default = b["one per step"], b["default"]
            print(f"{case} threads {threads}: one call per step {one:.0f} us/step, steps in one "
                  f"call (default) {default:.0f} us/step, ratio {one / default:.2f}", flush=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
