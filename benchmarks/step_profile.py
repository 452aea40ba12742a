"""Where one step goes: the pair pass, the fused particle pass (forces from the pair buffers,
walls, gravity, Euler update, scan) and the same pass without walls, each timed alone in a
tight loop (no Python between launches), against the whole ``Simulation.step``; the
difference is the Python side of the step (hooks, records, commit, checks) and the rebuilds.

    python benchmarks/step_profile.py --case builtin --threads 1 2
    python benchmarks/step_profile.py --case bed --n 10000 --threads 1 2
    python benchmarks/step_profile.py --case gas --n 10000 --threads 1 2
    python benchmarks/step_profile.py --case silo --threads 1 2

Workloads as in ``benchmarks/workloads.py`` (the bed is read from, or settled into, the cache
of ``benchmarks/throughput.py``; the silo is the quick hopper's, filled with its unsettled
lattice: ``workloads.silo_simulation``). The worker count is fixed (no chooser): a kernel profile.
Timings on a shared VM vary by up to 1.5x from run to run, so the kernels are timed in
``--rounds`` interleaved rounds of ``--repeats`` launches and the best round is kept. Run it
on an otherwise idle machine; it prints one line per thread count.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import workloads as wl  # noqa: E402
from grainflow.backends.cpu import launchers as L  # noqa: E402
from grainflow.forces.registry import WALL_ROWS  # noqa: E402


def build(case: str, n: int, threads: int, cache_dir: Path):
    if case == "builtin":
        return wl.builtin_simulation(threads)
    if case == "silo":
        return wl.silo_simulation(threads)
    if case == "gas":
        return wl.gas_simulation(wl.gas_state(n, 0.3), 0.3, threads)
    p = wl.BedParams(n=n)
    bed = wl.settle_bed(p, threads, cache_dir, log=lambda *a: None)
    return wl.bed_simulation(p, bed["x"], bed["v"], bed["omega"], threads)


def profile(case: str, n: int, threads: int, repeats: int, rounds: int, steps: int,
            cache_dir: Path, warm: int = 50) -> dict:
    sim = build(case, n, threads, cache_dir)
    sim.backend.chooser = None              # fixed worker count: this is a kernel profile
    sim.backend.workers = threads
    sim.backend.begin_step()
    sim.run(steps=warm)
    b, s = sim.backend, sim.system
    st, nl = s.state, s.neighbors
    kin, props, law, pairs = b.kinematics(s), b.properties(s), b.law(s), b.pairs(s)
    rec, bounds = b.terms_record(s, sim.terms), b.bounds(s)
    no_walls = tuple(a[:0].copy() if k == WALL_ROWS else a for k, a in enumerate(rec))
    out, loads = b.new_kinematics(st.n), b.new_loads(st.n)
    walls_in, walls_out = st.arrays["wall_history"], b.wall_history_next

    def particle_pass(terms):
        return lambda: L.euler_pass(st.n, b.threads, kin, props, law, terms, walls_in, walls_out,
                                    sim.dt, b.accumulator, loads, b.stats, bounds, out,
                                    *b.euler_scan_scratch())

    kernels = {
        "pair": lambda: L.pair_forces(pairs, kin, props, law, nl.history, nl.history_next,
                                      sim.dt, b.accumulator, b.stats),
        "particle": particle_pass(rec),
        "particle_no_walls": particle_pass(no_walls),
    }
    best = {}
    for name, fn in kernels.items():
        fn()
        best[name] = float("inf")
    for _ in range(rounds):
        for name, fn in kernels.items():
            t0 = time.perf_counter()
            for _ in range(repeats):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / repeats * 1e6)
    t0 = time.perf_counter()
    sim.run(steps=steps)
    step = (time.perf_counter() - t0) / steps * 1e6
    return {"threads": threads, "n": st.n, "pairs": nl.n_pairs, "step_us": step,
            "contacts": sim.diagnostics()["contacts"], **{f"{k}_us": v for k, v in best.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("builtin", "bed", "gas", "silo"), default="builtin")
    ap.add_argument("--n", type=int, default=10000, help="particles (bed, gas)")
    ap.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    ap.add_argument("--repeats", type=int, default=None,
                    help="launches per round (default: about 20 ms of work)")
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--steps", type=int, default=None, help="whole steps timed (default 1e7 / N)")
    ap.add_argument("--cache-dir", type=Path, default=Path("/tmp/grainflow_bench_cache"))
    args = ap.parse_args()
    n = 2000 if args.case == "builtin" else args.n
    repeats = args.repeats or max(5, int(2e5 / n))
    steps = args.steps or max(200, int(1e7 / n))
    for t in args.threads:
        r = profile(args.case, args.n, t, repeats, args.rounds, steps, args.cache_dir)
        other = r["step_us"] - r["pair_us"] - r["particle_us"]
        print(f"{args.case} threads {t}: N = {r['n']}, {r['pairs']} listed pairs, "
              f"{r['contacts']} contacts; pair pass {r['pair_us']:.0f} us, particle pass "
              f"{r['particle_us']:.0f} us ({r['particle_no_walls_us']:.0f} without walls), "
              f"whole step {r['step_us']:.0f} us, Python and rebuilds {other:.0f} us")


if __name__ == "__main__":
    main()
