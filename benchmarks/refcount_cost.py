"""What Numba's reference counting costs the per-step launchers: each launcher of
``grainflow.backends.cpu.launchers`` compiled twice from its source, with reference counting
(a plain ``njit(parallel=True)``, what ``jit.cpu_launcher`` gives) and without it (what
``jit.cpu_step_launcher`` gives, ``_nrt=False``), timed on the same state in interleaved
rounds (best round kept), with a check that both give the same loads.

    python benchmarks/refcount_cost.py --case builtin --threads 1
    python benchmarks/refcount_cost.py --case bed --n 10000 --threads 1

Workloads as in ``benchmarks/step_profile.py``. Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))

from step_profile import build  # noqa: E402

from grainflow.backends.cpu import launchers as L  # noqa: E402


def variants(fn):
    py = fn.py_func
    return {"refcounted": njit(parallel=True, fastmath=False, error_model="numpy")(py),
            "no refcounting": njit(parallel=True, fastmath=False, error_model="numpy",
                                   _nrt=False)(py)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("builtin", "bed", "gas"), default="builtin")
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--cache-dir", type=Path, default=Path("/tmp/grainflow_bench_cache"))
    args = ap.parse_args()
    sim = build(args.case, args.n, args.threads, args.cache_dir)
    sim.backend.chooser = None
    sim.backend.workers = args.threads
    sim.backend.begin_step()
    sim.run(steps=20)
    b, s = sim.backend, sim.system
    st, nl = s.state, s.neighbors
    kin, props, law, pairs = b.kinematics(s), b.properties(s), b.law(s), b.pairs(s)
    rec, bounds = b.terms_record(s, sim.terms), b.bounds(s)
    out, loads = b.new_kinematics(st.n), b.new_loads(st.n)
    walls_in, walls_out = st.arrays["wall_history"], b.wall_history_next
    calls = {
        "pair_forces": (pairs, kin, props, law, nl.history, nl.history_next, sim.dt,
                        b.accumulator, b.stats),
        "euler_pass": (st.n, b.threads, kin, props, law, rec, walls_in, walls_out, sim.dt,
                       b.accumulator, loads, b.stats, bounds, out,
                       *b.euler_scan_scratch()),
    }
    repeats = max(5, int(2e5 / st.n))
    for name, call in calls.items():
        fns = variants(getattr(L, name))
        results = {}
        for label, fn in fns.items():
            b.pair_buffer[...] = 0.0        # fresh pair loads for each variant (a particle
            b.buffer_blocks[...] = 0         # pass consumes them)
            if name == "euler_pass":
                L.pair_forces(*calls["pair_forces"])
            fn(*call)
            results[label] = [a.copy() for a in loads] + [b.pair_buffer.copy()]
        same = all(np.array_equal(x, y) for x, y in zip(*results.values()))
        best = dict.fromkeys(fns, float("inf"))
        for _ in range(args.rounds):
            for label, fn in fns.items():
                t0 = time.perf_counter()
                for _ in range(repeats):
                    fn(*call)
                best[label] = min(best[label], (time.perf_counter() - t0) / repeats * 1e6)
        print(f"{args.case} N = {st.n}, {args.threads} thread(s), {name}: "
              + ", ".join(f"{k} {v:.0f} us" for k, v in best.items())
              + f" (same results: {same})")


if __name__ == "__main__":
    main()
