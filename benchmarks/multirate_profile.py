"""Where a multirate coarse step's time goes on the cooling gas (benchmarks/hcs_protocol.py's
set-up): timers around the backend calls and the integrator's own steps, one run of
``--taus`` Haff times at t_c / 50, after a fixed Euler run of the same window (its wall time
for the ratio). Timers add a few microseconds per call: read shares, not absolute times.

    python benchmarks/multirate_profile.py [--n 10000] [--fraction 0.005] [--taus 0.02]
                                           [--substeps 25] [--substeps-path auto]
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

import hcs_protocol as H
import grainflow.backends.cpu.backend as B
from grainflow.integrators.multirate import MultirateIntegrator
from grainflow.neighbors.verlet import NeighborList

BACKEND_CALLS = ("mark_active", "grow_active", "multirate_substeps", "ballistic_step",
                 "rebuild", "euler_steps")
SCHEME_CALLS = ("_save", "_coarse_step", "_skin_for")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--fraction", type=float, default=0.005)
    ap.add_argument("--taus", type=float, default=0.02)
    ap.add_argument("--substeps", type=int, default=25)
    ap.add_argument("--substeps-path", default="auto", choices=B.SUBSTEP_PATHS,
                    help="the backend's multirate sub-steps (CpuBackend.substeps_path)")
    a = ap.parse_args(argv)
    B.CpuBackend.substeps_path = a.substeps_path
    state = H.initial_state(a.n, 1, a.fraction)
    tau = float(H.analytic.haff_time_constant(H.RESTITUTION, H.PHI, H.hcs.DIAMETER, H.hcs.T0))
    samples = np.linspace(0.0, a.taus * tau, 3)[1:]
    H.one_run(a.n, state, 1, a.fraction, "multirate", 50, samples[:1] / 20)
    fixed = H.one_run(a.n, state, 1, a.fraction, "fixed", 50, samples)
    seconds, calls = collections.defaultdict(float), collections.Counter()

    def timed(owner, name):
        fn = getattr(owner, name)

        def wrapper(self, *args, **kw):
            t0 = time.perf_counter()
            try:
                return fn(self, *args, **kw)
            finally:
                seconds[name] += time.perf_counter() - t0
                calls[name] += 1
        setattr(owner, name, wrapper)
        return fn

    saved = [(B.CpuBackend, n, timed(B.CpuBackend, n)) for n in BACKEND_CALLS]
    saved += [(MultirateIntegrator, n, timed(MultirateIntegrator, n)) for n in SCHEME_CALLS]
    saved += [(NeighborList, "reverse_index", timed(NeighborList, "reverse_index"))]
    try:
        m = H.one_run(a.n, state, 1, a.fraction, "multirate", 50, samples,
                      substeps=a.substeps)
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    total = m["wall"]
    print(f"fixed {fixed['wall']:.3f} s, multirate {total:.3f} s "
          f"({fixed['wall'] / total:.2f}x), active fraction {m['active_fraction']:.4f}, "
          f"redos {m['redos']}")
    for k in sorted(seconds, key=lambda k: -seconds[k]):
        print(f"{k:20s} {seconds[k] * 1e3:8.1f} ms {100 * seconds[k] / total:5.1f} % "
              f"{calls[k]:6d} calls {seconds[k] / calls[k] * 1e6:8.1f} us/call")


if __name__ == "__main__":
    main()
