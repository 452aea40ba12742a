"""Throughput of grainflow against LAMMPS on the frictional HCS box, side by side.

For every (phi, N, threads) the same initial state (grainflow's random fill) runs in grainflow
(``grainflow.cases.throughput.measure``) and, when ``lmp`` is installed (Debian package
``lammps``), in LAMMPS ``gran/hooke/history`` with as many MPI ranks as grainflow has threads,
for the same number of steps at the same dt. Writes one JSON file and replaces the table between
the markers in docs/benchmarks.md.

    python benchmarks/throughput.py --n 10000 100000 --phi 0.1 0.3 --threads 1 2 --steps 2000

Numbers depend on the machine and its load: compare the ratio measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "lammps"))

from grainflow.cases.throughput import DENSITY, initial_state, measure  # noqa: E402

BEGIN = "<!-- throughput-table:begin -->"
END = "<!-- throughput-table:end -->"


def run_lammps(state: dict, steps: int, ranks: int, workdir: Path) -> dict | None:
    """LAMMPS on the same state; None when lmp is not installed."""
    if shutil.which("lmp") is None:
        return None
    import run_lammps as rl            # benchmarks/lammps/
    import write_lammps_case as wlc

    n = state["x"].shape[0]
    case = workdir / f"lammps_n{n}"
    length = state["length"]
    wlc.write_lammps_case(case, state["x"], state["v"], np.full(n, state["radius"]), DENSITY,
                          np.zeros(3), np.full(3, length), k_n=1.0e4, restitution=0.9,
                          friction=0.3, steps=steps)
    return rl.run_case(case, ranks=ranks)


def table(rows: list[dict], command: str) -> str:
    lines = [f"Command: `{command}`", "",
             f"Machine: {platform.node()}, {platform.processor() or platform.machine()}, "
             f"{__import__('os').cpu_count()} cores (shared; load varies).", "",
             "| N | phi | threads/ranks | steps | grainflow ordering | "
             "grainflow [particle-steps/s] | "
             "LAMMPS [particle-steps/s] | grainflow / LAMMPS | rebuilds | bytes/particle "
             "(engine) | peak RSS [MB] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        g = r["grainflow"]
        lam = r.get("lammps")
        lam_rate = f"{lam['particle_steps_per_s']:.3g}" if lam else "n/a"
        ratio = f"{g['particle_steps_per_s'] / lam['particle_steps_per_s']:.2f}" if lam else "n/a"
        lines.append(f"| {g['n']:,} | {g['phi']} | {g['threads']} | {g['steps']} | "
                     f"{g['ordering']} | {g['particle_steps_per_s']:.3g} | {lam_rate} | {ratio} | "
                     f"{g['neighbor_rebuilds']} | {g['engine_bytes_per_particle']:.0f} | "
                     f"{g['peak_rss_mb']:.0f} |")
    return "\n".join(lines)


def update_docs(path: Path, text: str) -> None:
    doc = path.read_text() if path.exists() else f"# Benchmarks\n\n{BEGIN}\n{END}\n"
    if BEGIN not in doc:
        doc += f"\n{BEGIN}\n{END}\n"
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10000, 100000])
    ap.add_argument("--phi", type=float, nargs="+", default=[0.1, 0.3])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=2000,
                    help="timed steps for N = 1e4 (scaled by 1e4 / N, at least 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ordering", nargs="+", default=["none", "morton"],
                    help="grainflow spatial orderings to measure (LAMMPS sorts by default)")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--json", type=Path, default=HERE / "results" / "throughput.json")
    ap.add_argument("--docs", type=Path, default=HERE.parent / "docs" / "benchmarks.md")
    args = ap.parse_args(argv)
    command = "python benchmarks/throughput.py " + " ".join(argv if argv is not None
                                                             else sys.argv[1:])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for phi in args.phi:
            for n in args.n:
                state = initial_state(n, phi, args.seed)
                steps = max(100, int(args.steps * 1e4 / n))
                for threads in args.threads:
                    lam = None if args.no_lammps else run_lammps(state, steps, threads,
                                                                 Path(tmp))
                    for ordering in args.ordering:
                        g = measure(n, phi, steps, threads, args.seed, state, ordering)
                        rows.append({"grainflow": g, "lammps": lam})
                        print(json.dumps(rows[-1]), flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"command": command, "rows": rows}, indent=1))
    update_docs(args.docs, table(rows, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
