"""The time-stepping schemes on the Müller bubbling bed at equal accuracy of the bed's
observables (issue 13's benchmark, with issue 14's protocol).

Every run starts from the same settled bed (``muller.settle``) and is sampled as the Müller
validation samples it (``muller.measure``: the quick mode's sampling every 10 ms, or the full
mode's every 5 ms with ``--full``; averaging from the mode's start, 0.75 s or 3 s, to
``--t-end``). Observables: the bed pressure drop dp / (W/A) and the expansion (mean particle
height / settled) over the second half of the run, the time-averaged void fraction profiles at
16.4 and 31.2 mm and the vertical particle velocity profile at 19.9 mm (22 bins across the
bed).

- Reference: fixed symplectic Euler at the case's dt = t_c / 20 (the MFIX-Exa input's).
- Noise floor: ``--realizations`` more Euler runs, each from the settled bed with one
  particle's velocity changed by a different 1e-9 m/s: the bubbling bed is chaotic, so each
  is another realization of the same statistics; the floor of an observable is the largest
  difference of a realization from the reference (for a profile, the RMS difference over the
  bins).
- A scheme is as accurate as the reference where every observable differs from the
  reference's by at most twice the noise floor (issue 14's rule: differences below twice the
  noise floor do not count); its cost is its wall time against the reference's, on the same
  machine and threads, the runs taking turns.

    python benchmarks/muller_schemes.py [--t-end 3.0] [--full] [--realizations 1]
        [--schemes euler multirate adaptive] [--threads 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from grainflow.cases import muller

OBSERVABLES = ("dp_over_wa", "expansion", "void_16.4", "void_31.2", "velocity_19.9")
NUDGE = 1e-9
"""Velocity change [m/s] of one particle that makes another realization of the bed."""


def observables(data: dict) -> dict:
    """The run's observables (module docstring): scalars and profiles (lists, 22 bins)."""
    s = data["samples"]
    late = s["t"] >= 0.5 * data["mode"]["t_end"] - 1e-12
    gas_column = muller.GAS_DENSITY * muller.GRAVITY * muller.HEIGHT
    dp = float(np.mean(s["dp"][late])) - gas_column
    expansion = float(np.mean(s["mean_height"][late])) / data["bed"]["mean_height"]
    _, void16, void31, vel = muller._profiles(data, data["sums"], data["n_avg"])
    return {"dp_over_wa": dp / muller.weight_per_area(), "expansion": expansion,
            "void_16.4": void16.tolist(), "void_31.2": void31.tolist(),
            "velocity_19.9": np.nan_to_num(vel).tolist()}


def difference(a: dict, b: dict) -> dict:
    """Per observable: |a - b| for a scalar, the RMS over the bins for a profile."""
    out = {}
    for key in OBSERVABLES:
        x, y = np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float)
        out[key] = float(abs(x - y)) if x.ndim == 0 else float(np.sqrt(np.mean((x - y) ** 2)))
    return out


def one_run(bed: dict, scheme: str, full: bool, t_end: float, threads: int,
            nudge: float = 0.0) -> dict:
    """One sampled run of ``scheme`` from ``bed`` (particle 0's vertical velocity + nudge)."""
    start = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
             for k, v in bed.items()}
    start["v"][0, 1] += nudge
    t0 = time.perf_counter()
    data = muller.measure(quick=not full, threads=threads, bed=start, t_end=t_end,
                          scheme=scheme)
    wall = time.perf_counter() - t0
    return {"scheme": scheme, "nudge": nudge, "wall_s": wall, "steps": int(data["steps"]),
            "fluid_steps": int(data["fluid_steps"]), "observables": observables(data)}


def compare(runs: list[dict]) -> dict:
    """The noise floor, each scheme's differences from the reference and its verdict."""
    reference = runs[0]
    realizations = [r for r in runs[1:] if r["scheme"] == "euler" and r["nudge"] != 0.0]
    others = [r for r in runs[1:] if not (r["scheme"] == "euler" and r["nudge"] != 0.0)]
    floor = {k: 0.0 for k in OBSERVABLES}
    for r in realizations:
        d = difference(r["observables"], reference["observables"])
        floor = {k: max(floor[k], d[k]) for k in OBSERVABLES}
    schemes = {}
    for r in others:
        d = difference(r["observables"], reference["observables"])
        within = all(d[k] <= 2.0 * floor[k] for k in OBSERVABLES) if realizations else None
        schemes[r["scheme"]] = {"difference": d, "as_accurate": within,
                                "wall_s": r["wall_s"],
                                "speedup_wall": reference["wall_s"] / r["wall_s"]}
    return {"noise_floor": floor, "schemes": schemes}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=3.0, help="simulated seconds per run")
    ap.add_argument("--full", action="store_true", help="the full mode's sampling and start")
    ap.add_argument("--realizations", type=int, default=1,
                    help="nudged Euler runs for the noise floor")
    ap.add_argument("--schemes", nargs="+", default=["multirate", "adaptive"],
                    choices=[s for s in muller.FLUID_SCHEMES if s != "euler"] + ["euler"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.realizations < 0:
        raise SystemExit(f"--realizations: expected >= 0, got {a.realizations}")
    bed = muller.settle(a.threads)
    plan = [("euler", 0.0)] + [("euler", NUDGE * (k + 1)) for k in range(a.realizations)]
    plan += [(s, 0.0) for s in a.schemes]
    runs = []
    for scheme, nudge in plan:
        runs.append(one_run(bed, scheme, a.full, a.t_end, a.threads, nudge))
        r = runs[-1]
        print(f"{scheme:9s} nudge {nudge:.0e}: {r['wall_s']:.1f} s, dp/(W/A) "
              f"{r['observables']['dp_over_wa']:.4f}, expansion "
              f"{r['observables']['expansion']:.4f}", flush=True)
        out = {"command": "python benchmarks/muller_schemes.py " + " ".join(argv or []),
               "t_end": a.t_end, "full": a.full, "threads": a.threads, "runs": runs,
               "complete": len(runs) == len(plan), **compare(runs)}
        if a.json:  # after every run, so a run cut short keeps what it measured
            with open(a.json, "w") as f:
                json.dump(out, f, indent=1)
    print(json.dumps({k: out[k] for k in ("noise_floor", "schemes")}, indent=1))
    return out


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])
