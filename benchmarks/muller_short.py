"""A short stretch of the Müller bubbling bed, idle, timed: 0.15 s of bed after 0.01 s from the
settled state (cached in /tmp/grainflow_bench_cache/muller_settled.npz), for comparing runtime
settings side by side (docs/benchmarks.md, "Twenty-first session": the OpenMP spin count).

    for s in 300000 30000; do GOMP_SPINCOUNT=$s python benchmarks/muller_short.py; done
"""
import os
import time
from pathlib import Path

import numpy as np

from grainflow.cases import muller

CACHE = Path("/tmp/grainflow_bench_cache/muller_settled.npz")


def settled_state() -> dict:
    """The bed settled without gas (:func:`grainflow.cases.muller.settle`), cached."""
    if not CACHE.exists():
        CACHE.parent.mkdir(parents=True, exist_ok=True)
        st = muller.settle()
        np.savez(CACHE, x=st["x"], v=st["v"], omega=st["omega"])
    with np.load(CACHE) as z:
        return {k: z[k] for k in z.files}


def main() -> None:
    st = settled_state()
    sim = muller.simulation(coupled=muller.fluid())
    sim.add_particles(st["x"], np.full(muller.COUNT, 0.5 * muller.DIAMETER),
                      velocities=st["v"], omega=st["omega"])
    sim.run(time=0.01)
    t0 = time.perf_counter()
    sim.run(time=0.15)
    wall = time.perf_counter() - t0
    print(os.environ.get("GOMP_SPINCOUNT"), f"wall {wall:.2f} s for 0.15 s of bed", flush=True)


if __name__ == "__main__":
    main()
