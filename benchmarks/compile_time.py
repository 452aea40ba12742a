"""How long a fresh machine compiles before its first steps: the first Euler step and the
first adaptive steps of a small walled system, each in a new process with an empty Numba
cache (``NUMBA_CACHE_DIR`` set to a new temporary directory), then once more with that cache
filled (what every later run pays).

    python benchmarks/compile_time.py

A fresh clone (CI, a new user) pays the cold numbers once per launcher signature; they were
most of the unit tests' time (docs/benchmarks.md). Run it on an otherwise idle machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

CHILD = r"""
import time
import grainflow as gf
from grainflow.integrators.adaptive import AdaptiveIntegrator
mat = gf.Material("glass", 2500.0)
cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=1e3, restitution=0.5, friction=0.5))
dom = gf.Domain((0, 0, 0), (0.01, 0.01, 0.01), (True, True, False))
sim = gf.Simulation(dom, [mat], cm, gravity=(0, 0, -9.81), threads=2,
                    walls=[gf.PlaneWall((0, 0, 0), (0, 0, 1))])
sim.add_particles([[0.005, 0.005, 0.002], [0.005, 0.005, 0.003]], 0.4e-3)
t = time.perf_counter()
sim.run(steps=1)
euler = time.perf_counter() - t
t = time.perf_counter()
sim.run(steps=20)
steps = time.perf_counter() - t
sim.integrator = AdaptiveIntegrator()
t = time.perf_counter()
sim.run(steps=2)
print(euler, steps, time.perf_counter() - t)
"""


def timed(cache_dir: str) -> list[float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                         text=True, check=True)
    return [float(v) for v in out.stdout.split()]


def main() -> None:
    print(f"load average before: {os.getloadavg()}", flush=True)
    with tempfile.TemporaryDirectory() as cache:
        for label in ("empty cache", "filled cache"):
            euler, steps, adaptive = timed(cache)
            print(f"{label}: first Euler step {euler:.1f} s, next 20 steps (runs of steps "
                  f"in one call) {steps:.1f} s, first adaptive steps {adaptive:.1f} s",
                  flush=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
