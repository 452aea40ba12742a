"""Hopper discharge with the adaptive scheme against fixed-step symplectic Euler (issue 6).

    python benchmarks/hopper_adaptive.py [--orifice 8] [--tau 15] [--tol 3e-4] [--json] [--plot PATH]

The validation case's silo (grainflow.cases.hopper: 24 d silo, bed of about 7,500 spheres
settled to 15 d) discharges through one orifice for ``--tau`` time units tau = sqrt(d / g):
twice with the fixed step (dt = t_c / 50) from two beds settled from different random fills
(seeds 1 and 2: their difference is the statistical scatter), and once with the adaptive
scheme (default: the integrator's default tolerance, 3e-4) from the seed-1 bed. The adaptive discharge curve matches
when max_t |m_adaptive - m_fixed,1| <= max_t |m_fixed,2 - m_fixed,1|. Speed-up: wall seconds
of the fixed seed-1 discharge over those of the adaptive one (same bed, same machine, same
run of this script); also the ratio of force evaluations.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from grainflow.cases import hopper as hp
from grainflow.integrators.adaptive import DEFAULT_TOLERANCE


def _discharge(bed, orifice, t_end, scheme, tolerance=None):
    start = time.perf_counter()
    run = hp.discharge(bed, hp.QUICK["silo_d"], orifice, t_end, scheme=scheme,
                       tolerance=tolerance)
    run["wall_s"] = time.perf_counter() - start
    run["rate_kg_s"] = hp.discharge_rate(run["t"], run["mass"], hp.QUICK["t_start"] * hp.TAU,
                                         t_end * hp.TAU)
    return run


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--orifice", type=float, default=8.0, help="D0 / d")
    ap.add_argument("--tau", type=float, default=15.0, help="discharge time / tau")
    ap.add_argument("--tol", type=float, default=None, help=f"adaptive tolerance (default {DEFAULT_TOLERANCE:g})")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", default=None, help="PNG path for the discharge curves")
    a = ap.parse_args(argv)
    beds = {seed: hp.settle(hp.QUICK["silo_d"], hp.QUICK["fill_d"], seed=seed) for seed in (1, 2)}
    hp.discharge(beds[1], hp.QUICK["silo_d"], a.orifice, 0.5, scheme="adaptive")  # JIT warm-up
    fixed1 = _discharge(beds[1], a.orifice, a.tau, "euler")
    fixed2 = _discharge(beds[2], a.orifice, a.tau, "euler")
    adaptive = _discharge(beds[1], a.orifice, a.tau, "adaptive", a.tol)
    scatter = float(np.abs(fixed2["mass"] - fixed1["mass"]).max())
    deviation = float(np.abs(adaptive["mass"] - fixed1["mass"]).max())
    out = {
        "orifice_over_d": a.orifice, "discharge_tau": a.tau, "particles": beds[1]["n"],
        "tolerance": a.tol if a.tol is not None else DEFAULT_TOLERANCE,
        "scatter_kg": scatter, "adaptive_deviation_kg": deviation,
        "curve_matches": bool(deviation <= scatter),
        "rate_fixed_seed1_kg_s": fixed1["rate_kg_s"], "rate_fixed_seed2_kg_s": fixed2["rate_kg_s"],
        "rate_adaptive_kg_s": adaptive["rate_kg_s"],
        "wall_fixed_s": fixed1["wall_s"], "wall_adaptive_s": adaptive["wall_s"],
        "speedup": fixed1["wall_s"] / adaptive["wall_s"],
        "force_evaluations_fixed": fixed1["force_evaluations"],
        "force_evaluations_adaptive": adaptive["force_evaluations"],
        "force_evaluation_ratio": fixed1["force_evaluations"] / adaptive["force_evaluations"],
        "steps_fixed": fixed1["steps"], "steps_adaptive": adaptive["steps"],
    }
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for run, label in ((fixed1, "fixed dt = t_c/50, fill 1"), (fixed2, "fixed, fill 2"),
                           (adaptive, f"adaptive tol {a.tol or DEFAULT_TOLERANCE:g}, fill 1")):
            ax.plot(run["t"] / hp.TAU, 1e3 * run["mass"], label=label)
        ax.set_xlabel("t / tau [-]")
        ax.set_ylabel("discharged mass [g]")
        ax.set_title(f"D0 = {a.orifice:g} d: adaptive vs fixed step (speed-up "
                     f"{out['speedup']:.2f}x wall, {out['force_evaluation_ratio']:.2f}x evals)")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(a.plot, dpi=110)
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:30s} {v}")
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
