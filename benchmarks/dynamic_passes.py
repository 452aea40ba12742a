"""Dynamic hand-out of chunks inside the real step (engine issue 12): the fixed-step run's pair
pass and fused Euler particle pass with their chunks claimed through a shared atomic counter
(``benchmarks/dynamic_chunks.py``), against the static schedule, idle and beside busy loops.

    python benchmarks/dynamic_passes.py --case bed --bed-n 100000 --steps 200 --chunks 8 \\
        --busy-loops 2 --rounds 2 --idle

Settings (each in its own process, in turn; ``--chunks K`` for the K-chunk ones):
``static-T``: the engine as it is (T = ``--threads`` chunks, the chooser off, T workers);
``static-K``: K chunks, T workers, Numba's static schedule (K / T chunks each);
``dynamic-K``: K chunks, T workers, each claiming the next chunk when it has finished one;
``one``: T chunks on one worker.
The K-chunk settings give each chunk its own full pair buffer (48 B per particle per chunk: an
experiment, not the engine's layout) and run with ``NUMBA_NUM_THREADS=K`` so that the backend
accepts K chunks; the worker count stays T. Results do not depend on the schedule (each chunk
sums into its own buffer, the buffers are summed in chunk order): the script checks that the
dynamic and static K-chunk runs end in the same state (``state_sha``).

Prints one JSON line per run (particle-steps/s, us per step). Numbers from separate runs on a
shared machine wander by tens of per cent: compare settings measured side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

SETTINGS = ("static-T", "static-K", "dynamic-K", "one", "static-T:active", "static-T:passive",
            "dynamic-K:active", "dynamic-K:passive")
"""``:active`` / ``:passive``: the same with ``OMP_WAIT_POLICY`` set so (workers that wait at a
region's end spin until the next region, or sleep at once; unset: libgomp spins for a while,
then sleeps); ``:spinN`` (any setting): ``GOMP_SPINCOUNT=N``."""


def install_dynamic_launchers():
    """Replace the fixed-step run's compiled loop (``launchers.euler_steps``) by one whose two
    passes hand their chunks out through an atomic counter."""
    import numpy as np
    from numba import prange

    from dynamic_chunks import atomic_add_i64     # LLVM atomicrmw add through an intrinsic

    import grainflow.backends.cpu.launchers as L
    from grainflow.forces.registry import WALL_ROWS
    from grainflow.jit import cpu_step_launcher, cpu_step_sequence
    from grainflow.kernels.records import CHUNKS

    @cpu_step_launcher
    def dyn_pair_forces(pairs, kin, props, law, hist_in, hist_out, dt, acc, stats, counter,
                        workers):
        nchunks = pairs[CHUNKS].shape[0] - 1
        counter[0] = 0
        for w in prange(workers):
            while True:
                c = atomic_add_i64(counter, 0, 1)
                if c >= nchunks:
                    break
                L.pair_chunk(c, pairs, kin, props, law, hist_in, hist_out, dt, acc, stats)

    @cpu_step_launcher
    def dyn_euler_pass(n, nchunks, kin, props, law, terms, wall_in, wall_out, dt, acc, loads,
                       stats, bounds, out, res, red, counter, workers):
        step = (n + nchunks - 1) // nchunks
        counter[1] = 0
        for w in prange(workers):
            while True:
                c = atomic_add_i64(counter, 1, 1)
                if c >= nchunks:
                    break
                L.euler_chunk(c, step, n, kin, props, law, terms, wall_in, wall_out, dt, acc,
                              loads, stats, bounds, out, res)
        L.reduce_scan(res, red, nchunks)

    @cpu_step_sequence
    def dyn_euler_steps(k_max, t, dt, t_stop, t_end, eps_end, disp2_limit, overlap_limit, land,
                        n, nchunks, pairs, kin, props, law, terms, hist, wall_hist, acc, loads,
                        stats, bounds, res, red, counter, workers):
        k = 0
        full = dt * (1.0 + 1e-9)
        while k < k_max:
            s = L.run_step_size(k, red, stats, nchunks, disp2_limit, overlap_limit, t, t_stop,
                                t_end, eps_end, dt, full, land)
            if s == 0.0:
                break
            dyn_pair_forces(pairs, kin, props, law, hist, hist, s, acc, stats, counter, workers)
            dyn_euler_pass(n, nchunks, kin, props, law, terms, wall_hist, wall_hist, s, acc,
                           loads, stats, bounds, kin, res, red, counter, workers)
            L.advance_wall_rows(terms[WALL_ROWS], s)
            t = L.time_after(t, s, t_end)
            k += 1
        return k, t

    counter = np.zeros(2, dtype=np.int64)
    import numba

    def euler_steps(*args):
        return dyn_euler_steps(*args, counter, numba.get_num_threads())

    L.euler_steps = euler_steps


def child(args) -> dict:
    import numba
    import numpy as np
    import workloads as wl
    from throughput import BackgroundLoad, scheduler_share, scheduler_times

    t = args.threads
    setting = args.child.split(":")[0]
    chunks = {"static-T": t, "one": t}.get(setting, args.chunks)
    if setting == "dynamic-K":
        install_dynamic_launchers()
    sim = wl.case_simulation(args.case, chunks, Path("/tmp/grainflow_bench_cache"),
                             bed_n=args.bed_n, gas_n=args.gas_n, settle_threads=t)
    be = sim.backend
    be.chooser = None
    be.workers = 1 if setting == "one" else t
    numba.set_num_threads(be.workers)
    sim.run(steps=10)
    with BackgroundLoad(args.busy_loops):
        sched0 = scheduler_times()
        t0 = time.perf_counter()
        sim.run(steps=args.steps)
        wall = time.perf_counter() - t0
        sched = scheduler_share(sched0, scheduler_times(), wall, be.workers, args.steps)
    state_sha = wl.digest(np.concatenate([a.ravel() for a in
                                          (sim.state.x, sim.state.v, sim.state.omega)]))
    return {"case": args.case, "n": sim.state.n, "setting": args.child, "chunks": be.threads,
            "workers": be.workers, "busy_loops": args.busy_loops,
            "particle_steps_per_s": sim.state.n * args.steps / wall,
            "us_per_step": wall / args.steps * 1e6,
            "load1_before": os.getloadavg()[0], "state_sha": state_sha,
            **sched,
            "particle_steps_per_cpu_s": (sim.state.n * args.steps
                                         / (wall * be.workers * sched["cpu_use_percent"] / 100))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("gas", "builtin", "bed"), default="bed")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--chunks", type=int, default=8)
    ap.add_argument("--bed-n", type=int, default=100000)
    ap.add_argument("--gas-n", type=int, default=1000000)
    ap.add_argument("--busy-loops", type=int, default=2)
    ap.add_argument("--idle", action="store_true", help="also without busy loops")
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS),
                    help=f"of {', '.join(SETTINGS)}, or any of them with :spinN")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--json", default=None, help="append the runs to this JSON-lines file")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)), flush=True)
        return
    base = [sys.executable, __file__, "--case", args.case, "--steps", str(args.steps),
            "--threads", str(args.threads), "--chunks", str(args.chunks),
            "--bed-n", str(args.bed_n), "--gas-n", str(args.gas_n)]
    loads = [args.busy_loops] + ([0] if args.idle else [])
    for _ in range(args.rounds):
        for load in loads:
            for setting in args.settings:
                env = dict(os.environ)
                if setting.split(":")[0].endswith("-K"):
                    env["NUMBA_NUM_THREADS"] = str(max(args.chunks, args.threads))
                if ":" in setting:
                    suffix = setting.split(":")[1]
                    if suffix.startswith("spin"):
                        env["GOMP_SPINCOUNT"] = suffix[4:]
                    else:
                        env["OMP_WAIT_POLICY"] = suffix.upper()
                out = subprocess.run(base + ["--busy-loops", str(load), "--child", setting],
                                     capture_output=True, text=True, env=env)
                line = (out.stdout.strip().splitlines()[-1] if out.stdout.strip()
                        else out.stderr[-2000:])
                print(line, flush=True)
                if args.json and out.stdout.strip():
                    with open(args.json, "a") as f:
                        f.write(line + "\n")


if __name__ == "__main__":
    main()
