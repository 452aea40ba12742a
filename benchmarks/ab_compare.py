"""A/B timing of two checkouts of grainflow on one workload, robust to this VM's drift: one
worker process per checkout (its own ``src`` first on the path, its own Numba cache), both
built on the same state, and the two take turns in short bursts (the order alternating), so a
slow minute of the machine hits both. Each burst times the pair pass and the fused particle
pass (best of 3 x 10 launches) and 200 whole steps (``Simulation.run``, steps in one call).
Prints min and median per checkout and the median of the paired ratios A / B.

    git worktree add /tmp/base HEAD~1
    python benchmarks/ab_compare.py --a /tmp/base --b . --case gas --n 10000 --threads 2

Workloads as in ``benchmarks/step_profile.py``. The checkouts must share the launchers'
signatures from ``step_profile.build`` on; run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path


def worker(case: str, n: int, threads: int, steps: int) -> None:
    sys.path.insert(0, str(Path.cwd() / "benchmarks"))
    from step_profile import build
    from grainflow.backends.cpu import launchers as L
    sim = build(case, n, threads, Path("/tmp/grainflow_bench_cache"))
    sim.backend.chooser = None
    sim.backend.workers = threads
    sim.backend.begin_step()
    sim.run(steps=50)
    b, s = sim.backend, sim.system
    st, nl = s.state, s.neighbors
    acc = getattr(b, "accumulator", b.pair_buffer)      # before the accumulator: the buffer
    print("ready", flush=True)
    for _ in sys.stdin:
        kin, props, law, pairs = b.kinematics(s), b.properties(s), b.law(s), b.pairs(s)
        rec, bounds = b.terms_record(s, sim.terms), b.bounds(s)
        out, loads = b.new_kinematics(st.n), b.new_loads(st.n)
        springs = nl.history_next.copy()
        scan = (b.euler_scan_scratch() if hasattr(b, "euler_scan_scratch")
                else (b._chunk_scan, b._euler_scan))       # a checkout from before it

        def pair():
            L.pair_forces(pairs, kin, props, law, nl.history, springs, sim.dt, acc, b.stats)

        def particle():
            L.euler_pass(st.n, b.threads, kin, props, law, rec, st.arrays["wall_history"],
                         b.wall_history_next, sim.dt, acc, loads, b.stats, bounds, out,
                         *scan)
        res = {}
        for name, fn in (("pair", pair), ("particle", particle)):
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                for _ in range(10):
                    fn()
                best = min(best, (time.perf_counter() - t0) / 10 * 1e6)
            res[name] = best
        if hasattr(b, "discard_pending_loads"):    # the loads of the timed pair passes: stale
            b.discard_pending_loads()
        elif hasattr(b, "_loads_pending"):         # a checkout from before that method
            b._loads_pending = True
        t0 = time.perf_counter()
        sim.run(steps=steps)
        res["step"] = (time.perf_counter() - t0) / steps * 1e6
        print(json.dumps(res), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", type=Path, required=True, help="checkout A (e.g. the base)")
    ap.add_argument("--b", type=Path, required=True, help="checkout B (e.g. the change)")
    ap.add_argument("--case", choices=("builtin", "bed", "gas", "silo"), default="gas")
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.case, args.n, args.threads, args.steps)
        return
    trees = {"A": args.a.resolve(), "B": args.b.resolve()}
    procs = {}
    for k, d in trees.items():
        env = {**os.environ, "PYTHONPATH": str(d / "src")}
        procs[k] = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", "--a", ".", "--b", ".",
             "--case", args.case, "--n", str(args.n), "--threads", str(args.threads),
             "--steps", str(args.steps)],
            cwd=d, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if procs[k].stdout.readline().strip() != "ready":
            raise SystemExit(f"worker for {d} did not start")
    res = {k: [] for k in trees}
    for r in range(args.rounds):
        for k in (list(trees) if r % 2 == 0 else list(trees)[::-1]):
            procs[k].stdin.write("go\n")
            procs[k].stdin.flush()
            res[k].append(json.loads(procs[k].stdout.readline()))
    for p in procs.values():
        p.stdin.close()
        p.wait()
    print(f"A = {trees['A']}, B = {trees['B']}; load {os.getloadavg()[0]:.2f}")
    for key in ("pair", "particle", "step"):
        line = f"{args.case} N = {args.n}, {args.threads} thread(s), {key} us: "
        for k in trees:
            v = [x[key] for x in res[k]]
            line += f"{k} min {min(v):.0f} median {statistics.median(v):.0f}; "
        ratios = [a[key] / b[key] for a, b in zip(res["A"], res["B"])]
        print(line + f"median of paired A / B {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
