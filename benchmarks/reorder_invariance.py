"""How far a reordered run drifts from the unreordered one, against the case's round-off floor.

    python benchmarks/reorder_invariance.py [--speed 1.0] [--steps 1000] [--json]

Uses the invariance case of tests/unit/test_ordering.py (300 polydisperse frictional spinning
spheres at phi 0.35, periodic box, dt = t_c / 50) with its Gaussian velocities scaled to
``--speed`` [m/s] per component and spins to 100 rad/s per 1 m/s. Prints the relative
difference (positions modulo the box / box length, velocities / largest speed, spins / largest
spin; the largest of the three) after ``--steps`` steps between the reference (insertion
order, no reordering) and: two runs that only start from a random permutation (the floor:
another summation order, amplified by the collisions), and runs that reorder at every rebuild
with each method and timing, starting from a random permutation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "unit"))

import test_ordering as inv  # noqa: E402
from grainflow.ordering import ReorderPolicy, install  # noqa: E402

RUNS = (("morton", "before_rebuild"), ("morton", "after_rebuild"),
        ("morton-kdtree", "before_rebuild"), ("cell", "before_rebuild"),
        ("cell", "after_rebuild"))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=1.0, help="velocity scale [m/s]")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    x, r, v, omega, length = inv._invariance_case()
    case = (x, r, v * a.speed, omega * a.speed, length)   # the test's case moves at 1 m/s
    ref = inv._sim(case)
    dt = ref.dt
    ref.run(steps=a.steps, dt=dt)
    reference = inv._by_id(ref)

    def drift(method=None, when="before_rebuild", seed=0):
        sim = inv._sim(case)
        sim.permute(np.random.default_rng(seed).permutation(inv.N_INV))
        if method:
            install(sim, ReorderPolicy(method, every_rebuilds=1, when=when))
        sim.run(steps=a.steps, dt=dt)
        return float(inv._difference(inv._by_id(sim), reference, length))

    out = {"speed_m_s": a.speed, "steps": a.steps, "rebuilds": ref.neighbors.rebuilds,
           "floor_permuted_once": [drift(seed=0), drift(seed=7)],
           "reordered": {f"{m} {w}": drift(m, w) for m, w in RUNS}}
    if a.json:
        print(json.dumps(out))
    else:
        print(f"speed {a.speed} m/s, {a.steps} steps, {out['rebuilds']} rebuilds")
        print(f"  permuted once, no reordering: {out['floor_permuted_once']}")
        for k, d in out["reordered"].items():
            print(f"  {k:30s} {d:.3g}")
    return out


if __name__ == "__main__":
    main()
