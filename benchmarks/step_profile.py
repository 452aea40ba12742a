"""Where one step of the built-in case goes: the pair pass and the fused particle pass timed
alone in a tight loop (no Python between launches), against the whole ``Simulation.step``;
the difference is the Python side of the step (hooks, records, commit, checks).

    python benchmarks/step_profile.py --threads 2
    python benchmarks/step_profile.py --threads 1

Run it on an otherwise idle machine; it prints one line per thread count.
"""

from __future__ import annotations

import argparse
import time

from grainflow.backends.cpu import launchers as L
from grainflow.io.case_loader import build_simulation, load_builtin_case


def profile(threads: int, repeats: int = 2000, warm: int = 300) -> dict:
    sim = build_simulation(load_builtin_case(), threads=threads)
    sim.backend.chooser = None              # fixed worker count: this is a kernel profile
    sim.backend.workers = threads
    sim.run(steps=warm)
    b, s = sim.backend, sim.system
    st, nl = s.state, s.neighbors
    kin, props, law, pairs = b.kinematics(s), b.properties(s), b.law(s), b.pairs(s)
    rec, bounds = b.terms_record(s, sim.terms), b.bounds(s)
    out, loads = b.new_kinematics(st.n), b.new_loads(st.n)

    def bench(fn) -> float:
        fn()
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        return (time.perf_counter() - t0) / repeats * 1e6

    pair = bench(lambda: L.pair_forces(pairs, kin, props, law, nl.history, nl.history_next,
                                       sim.dt, b.pair_buffer, b.stats))
    particle = bench(lambda: L.euler_pass(st.n, b.threads, kin, props, law, rec,
                                          st.arrays["wall_history"], b.wall_history_next,
                                          sim.dt, b.pair_buffer, loads, b.stats, bounds, out,
                                          b._chunk_scan, b._euler_scan))
    t0 = time.perf_counter()
    sim.run(steps=repeats)
    step = (time.perf_counter() - t0) / repeats * 1e6
    return {"threads": threads, "n": st.n, "pair_us": pair, "particle_pass_us": particle,
            "step_us": step, "python_us": step - pair - particle,
            "contacts": sim.diagnostics()["contacts"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    ap.add_argument("--repeats", type=int, default=2000)
    args = ap.parse_args()
    for t in args.threads:
        r = profile(t, args.repeats)
        print(f"threads {t}: N = {r['n']}, pair pass {r['pair_us']:.1f} us, particle pass "
              f"{r['particle_pass_us']:.1f} us, whole step {r['step_us']:.1f} us, Python "
              f"{r['python_us']:.1f} us ({r['contacts']} contacts)")


if __name__ == "__main__":
    main()
