"""The worker chooser under contention: the 2e4-particle gas (``grainflow bench hcs --n 20000
--phi 0.3``) and the built-in case, with the chooser on (the default) or off (all workers),
alone and as two runs at once on the same cores.

    python benchmarks/workers.py --case gas --steps 2000
    python benchmarks/workers.py --case builtin --steps 5000

Prints one JSON line per run: particle-steps/s, us per step, the worker count at the end and
the chooser's switches. Numbers from separate runs on a shared machine wander by tens of per
cent: compare the pairs measured side by side.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time


def one(case: str, adapt: bool, steps: int) -> dict:
    if case == "builtin":
        from grainflow.io.case_loader import build_simulation, load_builtin_case
        sim = build_simulation(load_builtin_case())
    else:
        from grainflow.cases.throughput import build
        sim = build(20000, 0.3, None, 1, None, "default")
    if not adapt:
        sim.backend.chooser = None
        sim.backend.workers = sim.backend.threads
    sim.run(steps=100)
    t0 = time.perf_counter()
    sim.run(steps=steps)
    wall = time.perf_counter() - t0
    ch = sim.backend.chooser
    return {"case": case, "chooser": adapt, "particle_steps_per_s": sim.state.n * steps / wall,
            "us_per_step": wall / steps * 1e6, "workers": sim.backend.workers,
            "switches": ch.switches if ch else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("gas", "builtin"), default="gas")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--adapt", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(one(args.case, bool(args.adapt), args.steps)))
        return
    cmd = [sys.executable, __file__, "--child", "--case", args.case, "--steps", str(args.steps)]
    for adapt in (0, 1):
        alone = subprocess.run(cmd + ["--adapt", str(adapt)], capture_output=True, text=True)
        print("alone", alone.stdout.strip())
        procs = [subprocess.Popen(cmd + ["--adapt", str(adapt)], stdout=subprocess.PIPE,
                                  text=True) for _ in range(2)]
        for p in procs:
            print("two at once", p.communicate()[0].strip())


if __name__ == "__main__":
    main()
