"""The cost of one reordering and of one neighbour build, per ordering (issue 5).

On the throughput HCS box (or the bed of benchmarks/reorder.py): for each ordering, the
particles are put in its order and run for 3 steps; then the wall time of computing the
permutation again (the production case: a nearly ordered state re-sorted), of applying it
(``Simulation.permute``: every reordered field and the neighbour list renumbered), and of a
forced neighbour build in that order; each the median of ``--repeat`` interleaved repetitions
[ms]. For ``none`` the particles are in a random order (as a random fill inserts them).

    python benchmarks/reorder_costs.py --n 100000 --phi 0.1 --threads 1 --repeat 7
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from grainflow.cases.throughput import build
from grainflow.ordering import ORDERINGS

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from reorder import case_state  # noqa: E402


def costs(n: int, phi: float, case: str, threads: int, repeat: int, seed: int = 1) -> dict:
    state = case_state(case, n, phi, seed)
    sim = build(n, phi, threads, seed, state=state)
    sim.run(steps=5, dt=sim.dt)
    cutoff = 2.0 * float(sim.state.radius.max()) + sim.skin
    t = {m: {"order": [], "permute": [], "build": []} for m in ORDERINGS}
    for m in ORDERINGS:                  # compile each ordering once
        ORDERINGS[m](sim.state.x, sim.state.radius, sim.domain, cutoff=cutoff)
    rng = np.random.default_rng(seed)
    for _ in range(repeat):
        for m in ORDERINGS:
            st = sim.state
            # put the particles in m's order first (random order for none), run 3 steps, so
            # the timed reordering is the production one: a nearly ordered state re-sorted
            first = (rng.permutation(st.n) if m == "none"
                     else ORDERINGS[m](st.x, st.radius, sim.domain, cutoff=cutoff))
            sim.permute(first)
            sim.run(steps=3, dt=sim.dt)
            st = sim.state
            t0 = time.perf_counter()
            perm = ORDERINGS[m](st.x, st.radius, sim.domain, cutoff=cutoff)
            t1 = time.perf_counter()
            sim.permute(perm)
            t2 = time.perf_counter()
            sim.neighbors.invalidate()
            sim.ensure_neighbors()
            t3 = time.perf_counter()
            t[m]["order"].append(t1 - t0)
            t[m]["permute"].append(t2 - t1)
            t[m]["build"].append(t3 - t2)
    return {"case": case, "n": n, "phi": phi, "threads": threads, "repeat": repeat,
            "ms": {m: {k: 1e3 * float(np.median(v)) for k, v in d.items()} for m, d in t.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--phi", type=float, default=0.1)
    ap.add_argument("--case", choices=("uniform", "bed"), default="uniform")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)
    print(json.dumps(costs(a.n, a.phi, a.case, a.threads, a.repeat), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
