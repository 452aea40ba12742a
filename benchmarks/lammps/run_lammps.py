"""Run LAMMPS on a case written by ``write_lammps_case.py`` and report throughput.

Throughput is taken from LAMMPS's own line
``Loop time of X on P procs for K steps with N atoms`` (time spent in the
``run`` loop only: excludes ``read_data`` and setup), and reported as
``particle_steps_per_s = N * K / X`` [1/s].

Parallelism: MPI ranks via ``mpirun -np R`` and, where the LAMMPS binary has
the OPENMP package, OpenMP threads via ``-sf omp -pk omp T``.  The Debian 12
``lammps`` package (29Sep2021) is built *without* OPENMP, so ``--threads`` > 1
is refused unless the binary lists ``/omp`` styles in ``lmp -h``.

Examples::

    # existing case directory, 1 and 2 ranks, 2 repeats each
    python benchmarks/lammps/run_lammps.py --case /tmp/lmp_case --ranks 1 2 --repeat 2

    # generate the benchmark state and run it
    python benchmarks/lammps/run_lammps.py --n 100000 --phi 0.3 --steps 4000 \
        --ranks 1 2 --repeat 2 --json benchmarks/lammps/results_lammps.json
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import write_lammps_case as wlc  # noqa: E402

LOOP_RE = re.compile(
    r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
CPU_RE = re.compile(r"([0-9.]+)% CPU use with (\d+) MPI tasks x (\d+) OpenMP threads")
SECTIONS = ("Pair", "Neigh", "Comm", "Output", "Modify", "Other")
NEIGH_BUILDS_RE = re.compile(r"Neighbor list builds = (\d+)")
VERSION_RE = re.compile(r"LAMMPS \(([^)]*)\)")


def find_lmp() -> str:
    """Return the LAMMPS executable name found on PATH."""
    for name in ("lmp", "lmp_serial", "lmp_mpi", "lmp_stable"):
        if shutil.which(name):
            return name
    raise FileNotFoundError("no LAMMPS binary (lmp, lmp_serial, lmp_mpi, lmp_stable) on PATH")


def has_omp(lmp: str) -> bool:
    """True if the LAMMPS binary provides OPENMP (``/omp``) styles."""
    out = subprocess.run([lmp, "-h"], capture_output=True, text=True).stdout
    return "gran/hooke/history/omp" in out


def parse_log(text: str) -> dict:
    """Parse loop time [s], steps, atoms, ranks, threads, timing breakdown [s]
    and thermo rows from LAMMPS screen/log text."""
    m = LOOP_RE.search(text)
    if not m:
        raise RuntimeError("no 'Loop time' line in LAMMPS output")
    res = {
        "loop_time_s": float(m.group(1)),
        "procs": int(m.group(2)),
        "steps": int(m.group(3)),
        "atoms": int(m.group(4)),
    }
    c = CPU_RE.search(text)
    if c:
        res["cpu_use_percent"] = float(c.group(1))
        res["omp_threads"] = int(c.group(3))
    # "Section |  min time  |  avg time  |  max time  |%varavg| %total"
    res["sections_avg_s"], res["sections_percent"] = {}, {}
    for line in text.splitlines():
        f = [x.strip() for x in line.split("|")]
        if len(f) == 6 and f[0] in SECTIONS:
            res["sections_avg_s"][f[0]] = float(f[2])
            res["sections_percent"][f[0]] = float(f[5])
    nb = NEIGH_BUILDS_RE.search(text)
    if nb:
        res["neighbor_builds"] = int(nb.group(1))
    v = VERSION_RE.search(text)
    if v:
        res["lammps_version"] = v.group(1)
    # thermo block: header "Step Time c_ket c_ker CPU" then numeric rows
    rows, header, header_seen = [], None, None
    for line in text.splitlines():
        parts = line.split()
        if parts[:1] == ["Step"]:
            header = header_seen = parts
            continue
        if header and len(parts) == len(header):
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                header = None
        elif header and parts[:2] == ["Loop", "time"]:
            header = None
    res["thermo"] = rows
    res["thermo_header"] = header_seen
    return res


def run_case(case_dir, ranks=1, threads=1, lmp=None, tag=None, timeout=None) -> dict:
    """Run ``in.grainflow`` in ``case_dir`` once; return a result record.

    Parameters: ``ranks`` MPI ranks [-]; ``threads`` OpenMP threads per rank [-]
    (uses ``-sf omp``; requires an OPENMP build); ``timeout`` [s].
    The record has ``particle_steps_per_s`` [1/s], ``seconds`` (= loop time) [s],
    ``wall_s`` (whole process incl. read_data) [s] and the exact command.
    """
    lmp = lmp or find_lmp()
    case_dir = Path(case_dir)
    meta = json.loads((case_dir / wlc.META_FILE).read_text())
    log = f"log.r{ranks}t{threads}{('.' + tag) if tag else ''}.lammps"
    cmd = []
    if ranks > 1 or shutil.which("mpirun"):
        cmd += ["mpirun", "--allow-run-as-root", "-np", str(ranks), "--bind-to",
                "core" if ranks * threads <= os.cpu_count() else "none"]
    cmd += [lmp, "-in", wlc.INPUT_FILE, "-log", log, "-nocite"]
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    if threads > 1:
        if not has_omp(lmp):
            raise RuntimeError(f"{lmp} has no OPENMP package: cannot use -sf omp")
        cmd += ["-sf", "omp", "-pk", "omp", str(threads)]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=case_dir, capture_output=True, text=True, env=env,
                          timeout=timeout)
    wall = time.perf_counter() - t0
    load_after = os.getloadavg()
    if proc.returncode != 0:
        raise RuntimeError(f"LAMMPS failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                           f"{proc.stderr[-3000:]}")
    parsed = parse_log(proc.stdout)
    n, k, t = parsed["atoms"], parsed["steps"], parsed["loop_time_s"]
    thermo = parsed.pop("thermo")
    return {
        "n": n,
        "phi": meta["phi"],
        "steps": k,
        "ranks": ranks,
        "omp_threads": threads,
        "seconds": t,
        "particle_steps_per_s": n * k / t,
        "wall_s": wall,
        "loadavg_1min_before_after": [load_before[0], load_after[0]],
        "dt": meta["dt"],
        "generator": meta.get("generator"),
        "command": " ".join(cmd),
        "cwd": str(case_dir),
        "thermo_header": parsed.pop("thermo_header"),
        "thermo_first": thermo[0] if thermo else None,
        "thermo_last": thermo[-1] if thermo else None,
        "thermo": thermo,
        "timestamp": _dt.datetime.now().isoformat(timespec="seconds"),
        **{key: val for key, val in parsed.items()
           if key not in ("atoms", "steps", "procs")},
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--case", type=Path, help="existing case directory")
    src.add_argument("--n", type=int, help="generate the benchmark state with N particles")
    ap.add_argument("--phi", type=float, default=0.3, help="solid fraction (with --n)")
    ap.add_argument("--steps", type=int, default=1000, help="steps (with --n)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--thermo", type=int, default=1000, help="thermo interval (with --n)")
    ap.add_argument("--workdir", type=Path, default=Path("/tmp/grainflow_lammps"),
                    help="where generated cases go (with --n); large files, keep out of git")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1])
    ap.add_argument("--threads", type=int, nargs="+", default=[1],
                    help="OpenMP threads per rank (needs -sf omp support)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--lmp", default=None, help="LAMMPS executable (default: autodetect)")
    ap.add_argument("--json", type=Path, default=None,
                    help="append records to this JSON file (a list)")
    args = ap.parse_args(argv)

    if args.case is not None:
        case = args.case
    else:
        case = args.workdir / (f"n{args.n}_phi{args.phi:g}_s{args.steps}_seed{args.seed}"
                               f"_th{args.thermo}")
        if not (case / wlc.META_FILE).exists():
            wlc.main(["--n", str(args.n), "--phi", str(args.phi), "--steps", str(args.steps),
                      "--seed", str(args.seed), "--thermo", str(args.thermo),
                      "--out", str(case)])
    records = []
    for rep in range(args.repeat):
        for r in args.ranks:
            for t in args.threads:
                rec = run_case(case, r, t, args.lmp, tag=f"rep{rep}")
                rec["repeat"] = rep
                records.append(rec)
                print(f"N={rec['n']} phi={rec['phi']:.3f} steps={rec['steps']} ranks={r} "
                      f"threads={t} rep={rep}: loop {rec['seconds']:.2f} s, "
                      f"{rec['particle_steps_per_s']:.4g} particle-steps/s", flush=True)
                if args.json:
                    old = json.loads(args.json.read_text()) if args.json.exists() else []
                    args.json.write_text(json.dumps(old + [rec], indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
