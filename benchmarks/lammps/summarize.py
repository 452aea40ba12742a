"""Markdown table from ``results_lammps.json`` (records written by run_lammps.py).

Columns: N [-], phi [-], steps [-], MPI ranks, repeat, LAMMPS loop time [s],
particle-steps/s over the whole run [1/s], particle-steps/s over the first
``--window`` steps from the thermo CPU column [1/s] (a window common to all N,
because the gas cools and throughput drifts with the state), CPU use reported
by LAMMPS [%], 1-min load average before/after the run, neighbour builds,
and KE_trans(end)/KE_trans(0) [-].

Usage: ``python benchmarks/lammps/summarize.py [results.json] [--window 400]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def window_rate(rec: dict, window: int):
    """Particle-steps/s [1/s] between step 0 and step ``window`` (thermo rows)."""
    rows = {int(r[0]): r for r in rec.get("thermo") or []}
    if window not in rows:
        return None
    t = rows[window][-1] - rows[0][-1]
    return rec["n"] * window / t if t > 0 else None


def table(records, window: int = 400) -> str:
    """Return the Markdown table text for ``records``."""
    cols = ["N", "phi", "steps", "ranks", "run", "loop [s]", "particle-steps/s",
            f"p-steps/s, steps 0-{window}", "CPU %", "load 1-min before/after",
            "neigh builds", "KE(end)/KE(0)"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]

    def key(r):
        return (r["n"], round(r["phi"], 3), r["ranks"], r.get("repeat", 0))

    for r in sorted(records, key=key):
        w = window_rate(r, window)
        ke = r["thermo_last"][2] / r["thermo_first"][2]
        la = r.get("loadavg_1min_before_after", [float("nan")] * 2)
        cells = [f"{r['n']:.0e}", f"{r['phi']:.1f}", str(r["steps"]), str(r["ranks"]),
                 str(r.get("repeat", 0) + 1), f"{r['seconds']:.2f}",
                 f"{r['particle_steps_per_s']:.3g}", f"{w:.3g}" if w else "-",
                 f"{r.get('cpu_use_percent', float('nan')):.0f}",
                 f"{la[0]:.2f}/{la[1]:.2f}", str(r.get("neighbor_builds", "-")), f"{ke:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", type=Path, nargs="?",
                    default=Path(__file__).resolve().parent / "results_lammps.json")
    ap.add_argument("--window", type=int, default=400)
    args = ap.parse_args(argv)
    print(table(json.loads(args.results.read_text()), args.window))


if __name__ == "__main__":
    main()
