"""A short stretch of the Müller bubbling bed, idle, timed: 0.15 s of bed after 0.01 s from the
settled state (cached in /tmp/grainflow_bench_cache/muller_settled.npz), for comparing runtime
settings side by side (docs/benchmarks.md, "Twenty-first session": the OpenMP spin count).

    for s in 300000 30000; do GOMP_SPINCOUNT=$s python benchmarks/muller_short.py; done
"""
import os
import time
from pathlib import Path

import numpy as np

from grainflow.cases import muller as M
p = Path("/tmp/grainflow_bench_cache/muller_settled.npz")
p.parent.mkdir(parents=True, exist_ok=True)
if not p.exists():
    st = M.settle(); np.savez(p, x=st["x"], v=st["v"], omega=st["omega"])
z = np.load(p)
sim = M.simulation(coupled=M.fluid())
sim.add_particles(z["x"], np.full(M.COUNT, 0.5 * M.DIAMETER), velocities=z["v"], omega=z["omega"])
sim.run(time=0.01)
t0 = time.perf_counter(); sim.run(time=0.15); w = time.perf_counter() - t0
print(os.environ.get("GOMP_SPINCOUNT"), "wall %.2f s for 0.15 s of bed" % w, flush=True)
