"""The worker chooser under contention: the 2e4-particle gas (``grainflow bench hcs --n 20000
--phi 0.3``), the built-in case and the settled bed (``benchmarks/workloads.py``), alone and as
two runs at once on the same cores, or beside busy loops.

    python benchmarks/workers.py --case gas --steps 2000
    python benchmarks/workers.py --case builtin --steps 5000
    python benchmarks/workers.py --case bed --bed-n 10000 --threads 2 --steps 2000 \\
        --busy-loops 2 --settings chooser fixed-1 fixed-all --rounds 2

Without ``--busy-loops``: the chooser off (all workers) and on, each alone and as two runs at
once. With ``--busy-loops K``: each setting in turn (``--rounds`` times), K busy-loop
processes running from before its Simulation is built (``--loads-from start``, what the
start guess sees) or from its timed run's start (``timed``, what the probes must find), and
``--idle`` adds the same without them. Settings:
``chooser`` (the default), ``fixed-1`` and ``fixed-all`` (no chooser); ``--margin`` sets the
chooser's switching margin.

Prints one JSON line per run: particle-steps/s, us per step, the worker count at the start and
the end and the chooser's probes and switches. Numbers from separate runs on a shared machine
wander by tens of per cent: compare the pairs measured side by side.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from throughput import BackgroundLoad  # noqa: E402

CACHE_DIR = Path("/tmp/grainflow_bench_cache")
SETTINGS = ("chooser", "fixed-1", "fixed-all")


def build(case: str, threads: int | None, bed_n: int):
    import workloads as wl
    return wl.case_simulation(case, threads, CACHE_DIR, bed_n=bed_n)


def one(case: str, setting: str, steps: int, threads: int | None, bed_n: int,
        busy_loops: int, margin: float | None, loads_from: str = "start") -> dict:
    """One run of ``setting``; ``busy_loops`` < 0: the alone / two-at-once mode (100 warm-up
    steps), else that many busy loops from ``loads_from`` (10 warm-up steps)."""
    loops = max(busy_loops, 0)
    with BackgroundLoad(loops if loads_from == "start" else 0):
        return _measured(case, setting, steps, threads, bed_n, busy_loops, margin,
                         0 if loads_from == "start" else loops)


def _measured(case, setting, steps, threads, bed_n, busy_loops, margin, late_loops):
    from grainflow.backends.cpu.workers import WorkerChooser
    sim = build(case, threads, bed_n)
    be = sim.backend
    if setting.startswith("fixed"):
        be.chooser = None
        be.workers = 1 if setting == "fixed-1" else be.threads
    elif margin is not None:
        be.chooser = WorkerChooser(be.threads, margin=margin)
        be.workers = be.chooser.current
    start = be.workers
    sim.run(steps=100 if busy_loops < 0 else 10)
    with BackgroundLoad(late_loops):
        t0 = time.perf_counter()
        sim.run(steps=steps)
        wall = time.perf_counter() - t0
    ch = be.chooser
    return {"case": case, "setting": setting, "threads": be.threads, "loads_from": None,
            "busy_loops": max(busy_loops, 0), "margin": ch.margin if ch else None,
            "particle_steps_per_s": sim.state.n * steps / wall,
            "us_per_step": wall / steps * 1e6, "workers_start": start,
            "workers": be.workers, "probes": ch.probes if ch else None,
            "switches": ch.switches if ch else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("gas", "builtin", "bed"), default="gas")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--bed-n", type=int, default=10000)
    ap.add_argument("--busy-loops", type=int, default=None,
                    help="run each setting beside this many busy loops")
    ap.add_argument("--loads-from", choices=("start", "timed"), default="start",
                    help="busy loops running from before the Simulation is built (start) or "
                         "from the timed run's start (timed)")
    ap.add_argument("--idle", action="store_true", help="with --busy-loops: also without")
    ap.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    ap.add_argument("--margin", type=float, default=None)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    loops = -1 if args.busy_loops is None else args.busy_loops
    if args.child:
        res = one(args.case, args.child, args.steps, args.threads, args.bed_n, loops,
                  args.margin, args.loads_from)
        res["loads_from"] = args.loads_from if loops > 0 else None
        print(json.dumps(res), flush=True)
        return
    cmd = [sys.executable, __file__, "--case", args.case, "--steps", str(args.steps),
           "--bed-n", str(args.bed_n), "--loads-from", args.loads_from]
    cmd += ["--threads", str(args.threads)] if args.threads else []
    cmd += ["--margin", str(args.margin)] if args.margin is not None else []
    if args.busy_loops is None:                    # alone and two at once, chooser off / on
        for setting in ("fixed-all", "chooser"):
            alone = subprocess.run(cmd + ["--child", setting], capture_output=True, text=True)
            print("alone", alone.stdout.strip().splitlines()[-1])
            procs = [subprocess.Popen(cmd + ["--child", setting], stdout=subprocess.PIPE,
                                      text=True) for _ in range(2)]
            for p in procs:
                print("two at once", p.communicate()[0].strip().splitlines()[-1])
        return
    loads = [args.busy_loops] + ([0] if args.idle else [])
    for _ in range(args.rounds):
        for load in loads:
            for setting in args.settings:
                out = subprocess.run(cmd + ["--busy-loops", str(load), "--child", setting],
                                     capture_output=True, text=True)
                print(out.stdout.strip().splitlines()[-1] if out.stdout.strip()
                      else out.stderr[-2000:], flush=True)


if __name__ == "__main__":
    main()
