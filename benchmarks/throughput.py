"""Throughput of grainflow against LAMMPS on three workloads, side by side (issues 2 and 12).

Workloads (``--cases``, see benchmarks/workloads.py):

- ``gas``: the frictional cooling box of ``grainflow.cases.throughput`` (periodic, phi
  ``--phi``, N ``--n``);
- ``bed``: N ``--bed-n`` spheres settled under gravity in a closed box of 6 plane walls,
  settled once by grainflow and cached (``--cache-dir``) by N and every parameter;
- ``builtin``: the 2,000-particle built-in case (``grainflow run`` without a case file) from
  its initial state, ``--builtin-steps`` steps.

For every workload, N and thread count T the same initial state runs in LAMMPS (``lmp``,
``pair_style gran/hooke/history``, ``fix wall/gran hooke/history`` for the walls, ``fix
gravity``; T MPI ranks) and in grainflow (T Numba threads) with its ``default`` settings
(the Simulation as built, no options) and its ``best`` settings (``--best-ordering``
reordering), each in its own process, for the same steps at the same dt. Both codes first run
``--warmup`` steps (not timed; grainflow's Numba compilation happens there), then the timed
steps: throughput = N x steps / wall seconds of that loop (LAMMPS: its "Loop time" of the
second ``run``). After the run both report contacts, wall contacts and kinetic energy
(translational + rotational) of the same final step, to check that they simulated the same
state. ``--background-load [K]`` repeats every run with K CPU-bound busy loops running for
the whole run (default K = one per core) and reports loaded/idle and the ratio of ratios
(grainflow loaded/idle over LAMMPS loaded/idle). The 1-minute load average before each run is
recorded. LAMMPS's ranks run pinned to cores as Open MPI pins them by default
(``--lammps-bind none``: left to the scheduler; ``--lammps-bind core none``: both, taking
turns); grainflow's threads are left to the scheduler, as a user's run is, and ``--pinned``
adds each variant pinned (``<variant>-pinned``: the process on cores 0 .. T-1, each OpenMP
thread on one). ``--grainflow-env KEY=VALUE ..`` sets variables for grainflow's worker
processes. ``--repeats K`` runs each code K times per row and load, the codes taking turns (a
slow minute of this shared VM then hits both), and keeps each code's fastest run (all rates
in the JSON, ``repeats``). Writes JSON (``--json``, rewritten after every run) and replaces
the tables between the markers in docs/benchmarks.md (the gas table between ``throughput-table`` markers, the
full comparison between ``lammps-comparison`` markers).

    python benchmarks/throughput.py --cases gas bed builtin --background-load

Numbers depend on the machine and its load: compare ratios measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "lammps"))
sys.path.insert(0, str(HERE))

import workloads as wl  # noqa: E402

BEGIN = "<!-- throughput-table:begin -->"
END = "<!-- throughput-table:end -->"
CMP_BEGIN = "<!-- lammps-comparison:begin -->"
CMP_END = "<!-- lammps-comparison:end -->"
RESULT_TAG = "GRAINFLOW_RESULT "
FINAL_RE = re.compile(r"^GRAINFLOW_FINAL (\S+) (\S+) (\S+) (\S+)\s*$", re.M)
MEMORY_RE = re.compile(r"Per MPI rank memory allocation \(min/avg/max\) = "
                       r"([0-9.eE+-]+) \| ([0-9.eE+-]+) \| ([0-9.eE+-]+) Mbytes")
DANGEROUS_RE = re.compile(r"Dangerous builds = (\d+)")
MAXRSS_RE = re.compile(r"Maximum resident set size: ([0-9.eE+-]+) Mbyte")


# -- background load --------------------------------------------------------------------------
class BackgroundLoad:
    """K CPU-bound busy-loop processes for the duration of a ``with`` block (K = 0: none).
    Each is stopped by its own pid (terminate, then kill) when the block ends."""

    def __init__(self, k: int):
        self.k = int(k)
        self.procs: list[subprocess.Popen] = []

    def __enter__(self):
        for _ in range(self.k):
            self.procs.append(subprocess.Popen(
                [sys.executable, "-S", "-c", "while True: pass"],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = []
        return False


def load_average() -> float:
    return float(os.getloadavg()[0])


# -- grainflow: one measured run in its own process --------------------------------------------
def _build(spec: dict):
    """The Simulation of a worker spec (built in :func:`main`)."""
    w = spec["workload"]
    if w == "gas":
        with np.load(spec["state"]) as z:
            state = {k: z[k] for k in z.files}
        return wl.gas_simulation(state, spec["phi"], spec["threads"], spec["seed"])
    if w == "bed":
        state = wl.load_bed_npz(Path(spec["state"]))
        p = wl.BedParams(**spec["bed"])
        return wl.bed_simulation(p, state["x"], state["v"], state["omega"], spec["threads"])
    if w == "builtin":
        return wl.builtin_simulation(spec["threads"])
    raise ValueError(w)


def engine_bytes(sim) -> int:
    """Bytes the engine holds for the particles: state and neighbour list (their public
    ``nbytes()``) plus the per-step scratch the engine documents (per-thread force/torque
    buffers, 6 doubles per particle and thread, and the wall-spring scratch copy, 3 doubles
    per particle and wall); the engine's own public count, ``Simulation.engine_nbytes()``,
    wins where it exists."""
    for name in ("engine_nbytes", "nbytes"):
        if callable(getattr(sim, name, None)):
            return int(getattr(sim, name)())
    n = sim.state.n
    return int(sim.state.nbytes() + sim.neighbors.nbytes()
               + 8 * n * (6 * sim.threads + 3 * len(sim.walls)))


def thread_schedstats() -> dict[str, tuple[int, int, int]]:
    """Per thread of this process (by thread id), ``/proc/self/task/<tid>/schedstat``: time on
    a CPU [ns], time runnable but waiting for one [ns], time slices; {} where unreadable."""
    out = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                a, b, c = (int(v) for v in f.read().split()[:3])
        except (OSError, ValueError):
            continue
        out[tid] = (a, b, c)
    return out


def scheduler_times() -> dict:
    """This process's CPU accounting so far: CPU time of all its threads [s]
    (``time.process_time``), voluntary and involuntary context switches (``getrusage``), and
    over its threads (:func:`thread_schedstats`) the time runnable but waiting for a CPU [s]
    and the time slices: where a loaded run's time goes."""
    stats = thread_schedstats().values()
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"cpu_s": time.process_time(), "voluntary": ru.ru_nvcsw,
            "involuntary": ru.ru_nivcsw, "runqueue_s": sum(s[1] for s in stats) * 1e-9,
            "slices": sum(s[2] for s in stats)}


def scheduler_share(before: dict, after: dict, seconds: float, workers: int,
                    steps: int) -> dict:
    """What the timed run got from the scheduler: per thread of ``workers``, the mean share
    of the wall time ``seconds`` [s] spent on a CPU (``cpu_use_percent``, as LAMMPS reports
    "% CPU use" per rank) and spent runnable but waiting for a CPU (``runqueue_percent``);
    context switches per step."""
    d = {k: after[k] - before[k] for k in after}
    span = max(seconds * workers, 1e-12)
    return {"cpu_use_percent": 100.0 * d["cpu_s"] / span,
            "runqueue_percent": 100.0 * d["runqueue_s"] / span,
            "voluntary_switches_per_step": d["voluntary"] / max(steps, 1),
            "involuntary_switches_per_step": d["involuntary"] / max(steps, 1),
            "slices_per_step": d["slices"] / max(steps, 1)}


def worker(spec: dict) -> dict:
    """Build, warm up, time ``spec["steps"]`` steps; the result as a JSON-able dict. With
    ``spec["cpus"]`` the process (and every thread it starts) is pinned to those cores
    first."""
    if spec.get("cpus"):
        os.sched_setaffinity(0, spec["cpus"])
    t0 = time.perf_counter()
    sim = _build(spec)
    x_digest = wl.digest(sim.state.x)
    wl.apply_variant(sim, spec["variant"], spec["best_ordering"], spec["best_every"])
    reorderer = getattr(sim, "reorderer", None)        # the default's own reordering included
    if spec["warmup"]:
        sim.run(steps=spec["warmup"])
    setup = time.perf_counter() - t0
    rebuilds0 = sim.neighbors.rebuilds
    reorders0 = reorderer.reorders if reorderer is not None else 0
    sched0 = scheduler_times()
    t0 = time.perf_counter()
    sim.run(steps=spec["steps"])
    seconds = time.perf_counter() - t0
    sched = scheduler_share(sched0, scheduler_times(), seconds, sim.threads, spec["steps"])
    d = sim.diagnostics()
    n = sim.state.n
    counted = wl.final_contacts(sim)
    contacts, walls = counted if counted is not None else (d["contacts"], d["wall_contacts"])
    return {
        "code": "grainflow", "variant": spec["variant"],
        "label": wl.variant_label(spec["variant"], spec["best_ordering"]),
        "ordering": reorderer.policy.method if reorderer is not None else "none",
        "n": n, "threads": sim.threads, "steps": spec["steps"], "warmup": spec["warmup"],
        "seconds": seconds, "particle_steps_per_s": n * spec["steps"] / seconds,
        "setup_seconds": setup, "dt": sim.dt, "skin": sim.skin,
        "neighbor_rebuilds": sim.neighbors.rebuilds - rebuilds0,
        "reorders": (reorderer.reorders - reorders0) if reorderer is not None else 0,
        "contacts": int(contacts), "wall_contacts": int(walls),
        "contacts_counted_from": "final state.x" if counted is not None else "diagnostics()",
        "contacts_engine": int(d["contacts"]), "wall_contacts_engine": int(d["wall_contacts"]),
        "ke_trans": float(d["kinetic_energy"]), "ke_rot": float(d["rotational_energy"]),
        "engine_bytes_per_particle": engine_bytes(sim) / n,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "initial_x_digest": x_digest,
        "worker_chooser": (sim.backend.chooser.state_dict()
                           if getattr(sim.backend, "chooser", None) is not None else None),
        **sched,
    }


def run_grainflow(spec: dict, load: int, timeout: float, env: dict | None = None) -> dict:
    """One grainflow measurement in a fresh process (its own peak RSS, no state carried
    over), under ``load`` busy loops, with ``env`` added to its environment."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
    before = load_average()
    with BackgroundLoad(load):
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              env=dict(os.environ, **(env or {})))
    if proc.returncode != 0:
        raise RuntimeError(f"grainflow worker failed ({proc.returncode}):\n"
                           f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(RESULT_TAG)]
    if not lines:
        raise RuntimeError(f"grainflow worker printed no result:\n{proc.stdout[-3000:]}")
    res = json.loads(lines[-1][len(RESULT_TAG):])
    res.update(background_load=load, loadavg_1min_before=before)
    return res


# -- LAMMPS: one measured run -----------------------------------------------------------------
PIN_ENV = {"OMP_PROC_BIND": "true", "OMP_PLACES": "cores"}
"""The environment of a pinned grainflow run (with the process's affinity set in the worker)."""


def lammps_code(bind: str, binds: list[str]) -> str:
    """The row code of a LAMMPS run with ``--bind-to bind``: "lammps" for the first of
    ``binds`` (the one grainflow's rows are compared with), else "lammps-bind-<bind>"."""
    return "lammps" if bind == binds[0] else f"lammps-bind-{bind}"


def lammps_label(bind: str, binds: list[str]) -> str:
    return "LAMMPS" if len(binds) == 1 else f"LAMMPS, --bind-to {bind}"


def run_lammps(case_dir: Path, ranks: int, warmup: int, steps: int, load: int,
               timeout: float, bind: str = "core") -> dict:
    """Run ``in.grainflow`` in ``case_dir`` with ``ranks`` MPI ranks under ``load`` busy
    loops; parse the measured run (the second ``run`` when there is a warm-up), the final
    state, the engine memory ("Per MPI rank memory allocation", average x ranks) and the peak
    RSS (rank 0's maximum resident set size from ``info memory``, x ranks). ``bind``: Open
    MPI's ``--bind-to`` ("core", its default for up to two ranks, pins each rank to a core;
    "none" leaves the ranks to the scheduler, as grainflow's threads are by default)."""
    import run_lammps as rl
    lmp = rl.find_lmp()
    cmd = []
    if ranks > 1 or shutil.which("mpirun"):
        cmd += ["mpirun", "--allow-run-as-root", "-np", str(ranks), "--bind-to",
                bind if ranks <= (os.cpu_count() or 1) else "none"]
    log = f"log.r{ranks}.l{load}.lammps"
    cmd += [lmp, "-in", "in.grainflow", "-log", log, "-nocite"]
    before = load_average()
    with BackgroundLoad(load):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=case_dir, capture_output=True, text=True,
                              env=dict(os.environ, OMP_NUM_THREADS="1"), timeout=timeout)
        wall = time.perf_counter() - t0
    text = proc.stdout
    (case_dir / f"screen.r{ranks}.l{load}.txt").write_text(text + proc.stderr)
    if proc.returncode != 0:
        raise RuntimeError(f"LAMMPS failed ({proc.returncode}) in {case_dir}:\n"
                           f"{text[-3000:]}\n{proc.stderr[-2000:]}")
    loops = list(rl.LOOP_RE.finditer(text))
    k = 1 if warmup else 0
    if len(loops) < k + 1 or int(loops[k].group(3)) != steps:
        raise RuntimeError(f"LAMMPS: no measured run of {steps} steps in {case_dir}")
    m = loops[k]
    seconds, n = float(m.group(1)), int(m.group(4))
    head, tail = text[:m.start()], text[m.end():]
    mem = list(MEMORY_RE.finditer(head))
    builds = rl.NEIGH_BUILDS_RE.search(tail)
    dangerous = DANGEROUS_RE.search(tail)
    cpu = rl.CPU_RE.search(tail)
    final = FINAL_RE.search(text)
    if final is None:
        raise RuntimeError(f"LAMMPS: no GRAINFLOW_FINAL line in {case_dir}")
    ke, ker, contacts, walls = (float(g) for g in final.groups())
    rss = MAXRSS_RE.search(text)
    return {
        "code": "lammps", "variant": "lammps", "label": "LAMMPS", "n": n, "threads": ranks,
        "steps": steps, "warmup": warmup, "seconds": seconds,
        "particle_steps_per_s": n * steps / seconds, "wall_s": wall,
        "neighbor_rebuilds": int(builds.group(1)) if builds else None,
        "dangerous_builds": int(dangerous.group(1)) if dangerous else None,
        "cpu_use_percent": float(cpu.group(1)) if cpu else None,
        "contacts": int(round(contacts)), "wall_contacts": int(round(walls)),
        "ke_trans": ke, "ke_rot": ker,
        "engine_bytes_per_particle": (float(mem[-1].group(2)) * 1024 ** 2 * ranks / n
                                      if mem else None),
        "peak_rss_mb": float(rss.group(1)) * ranks if rss else None,
        "peak_rss_rank0_mb": float(rss.group(1)) if rss else None,
        "command": " ".join(cmd), "cwd": str(case_dir),
        "background_load": load, "loadavg_1min_before": before,
    }


# -- the configurations -----------------------------------------------------------------------
def scaled_steps(steps_1e4: int, n: int) -> int:
    return max(100, int(steps_1e4 * 1e4 / n))


def configurations(args, tmp: Path, log=print):
    """Yield (config, description) per workload and N: ``config`` names the case and holds
    the worker spec fields; ``description`` is :func:`workloads.lammps_description` of the
    built Simulation (the state both codes start from)."""
    threads_max = max(args.threads)
    for case in args.cases:
        if case == "gas":
            for phi in args.phi:
                for n in args.n:
                    state = wl.gas_state(n, phi, args.seed)
                    path = tmp / f"gas_n{n}_phi{phi:g}.npz"
                    np.savez(path, **state)
                    desc = wl.lammps_description(
                        wl.gas_simulation(state, phi, None, args.seed))
                    yield ({"workload": "gas", "label": f"gas phi={phi:g}", "n": n,
                            "phi": phi, "seed": args.seed, "state": str(path),
                            "steps": scaled_steps(args.steps, n)}, desc)
        elif case == "bed":
            for n in args.bed_n:
                p = wl.BedParams(n=n, settle_tol=args.settle_tol, seed=args.seed)
                state = wl.settle_bed(p, threads_max, args.cache_dir, log=log)
                path = args.cache_dir / f"bed_n{n}_{p.key()}.npz"
                sim = wl.bed_simulation(p, state["x"], state["v"], state["omega"], None)
                desc = wl.lammps_description(sim)
                del sim
                yield ({"workload": "bed", "label": "bed", "n": n, "phi": None,
                        "seed": args.seed, "state": str(path), "bed": asdict(p),
                        "steps": scaled_steps(args.steps, n),
                        "settle": state["info"]}, desc)
        elif case == "builtin":
            sim = wl.builtin_simulation(None)
            desc = wl.lammps_description(sim)
            steps = args.builtin_steps or wl.builtin_steps(sim)
            del sim
            yield ({"workload": "builtin", "label": "builtin", "n": desc["x"].shape[0],
                    "phi": None, "seed": None, "state": None, "steps": steps}, desc)
        else:
            raise ValueError(f"unknown case {case!r} (known: {', '.join(wl.WORKLOADS)})")


def _rel(a, b):
    if a is None or b is None:
        return None
    if b == 0:
        return 0.0 if a == 0 else math.inf
    return a / b - 1.0


def agreement(g: dict, lam: dict | None) -> dict:
    """Relative differences of grainflow's final state to LAMMPS's (same run length)."""
    if lam is None:
        return {}
    return {"contacts_rel": _rel(g["contacts"], lam["contacts"]),
            "wall_contacts_rel": _rel(g["wall_contacts"], lam["wall_contacts"]),
            "ke_rel": _rel(g["ke_trans"] + g["ke_rot"], lam["ke_trans"] + lam["ke_rot"]),
            "ke_trans_rel": _rel(g["ke_trans"], lam["ke_trans"])}


# -- tables and docs --------------------------------------------------------------------------
def _fmt(v, spec=".3g", none="n/a"):
    return none if v is None else format(v, spec)


def _pct(v):
    return "n/a" if v is None else f"{100 * v:+.1f} %"


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node()}, {model}, {os.cpu_count()} cores"


def comparison_table(rows: list[dict], command: str, loaded: bool, tol: float) -> str:
    """Markdown: one line per workload x N x threads x code (LAMMPS, grainflow variants)."""
    cols = ["workload", "N", "threads/ranks", "steps", "code",
            "particle-steps/s", "grainflow / LAMMPS"]
    if loaded:
        cols += ["loaded particle-steps/s", "loaded / idle", "ratio of ratios"]
    cols += ["contacts (wall)", "KE [J]", "vs LAMMPS: contacts, KE", "rebuilds",
             "bytes/particle (engine)", "peak RSS [MB]", "load 1-min before"]
    lines = [f"Command: `{command}`", "",
             f"Machine: {machine()}.", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    flagged = 0
    for r in rows:
        idle, ld = r["idle"], r.get("loaded")
        lam = r.get("lammps_idle")
        ratio = (idle["particle_steps_per_s"] / lam["particle_steps_per_s"]
                 if lam and r["code"] != "lammps" else None)
        cells = [r["label"], f"{r['n']:,}", str(r["threads"]), str(r["steps"]), r["code_label"],
                 _fmt(idle["particle_steps_per_s"]),
                 "-" if r["code"] == "lammps" else _fmt(ratio, ".2f")]
        if loaded:
            lo_idle = (ld["particle_steps_per_s"] / idle["particle_steps_per_s"]) if ld else None
            cells += [_fmt(ld["particle_steps_per_s"]) if ld else "n/a", _fmt(lo_idle, ".2f"),
                      "-" if r["code"] == "lammps" else _fmt(r.get("ratio_of_ratios"), ".2f")]
        agree = r.get("agreement") or {}
        mark = ""
        if agree and any(abs(agree[k]) > tol for k in ("contacts_rel", "ke_rel")
                         if agree.get(k) is not None):
            mark, flagged = " (!)", flagged + 1
        cells += [f"{idle['contacts']:,} ({idle['wall_contacts']:,})",
                  f"{idle['ke_trans'] + idle['ke_rot']:.4g}",
                  "-" if r["code"] == "lammps" else
                  f"{_pct(agree.get('contacts_rel'))}, {_pct(agree.get('ke_rel'))}{mark}",
                  _fmt(idle.get("neighbor_rebuilds"), "d"),
                  _fmt(idle.get("engine_bytes_per_particle"), ".0f"),
                  _fmt(idle.get("peak_rss_mb"), ".0f"),
                  f"{idle['loadavg_1min_before']:.2f}"
                  + (f" / {ld['loadavg_1min_before']:.2f}" if ld else "")]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Throughput = N x steps / wall seconds of the timed loop (after "
              f"{rows[0]['warmup'] if rows else 0} untimed warm-up steps in both codes). "
              "Contacts, wall contacts and KE (translational + rotational) after the "
              "run, with grainflow's relative difference to LAMMPS"
              + ("; no LAMMPS run to compare with." if not any(r.get("lammps_idle")
                                                                 for r in rows) else
                 f"; (!) marks a difference above {100 * tol:g} % ({flagged} rows)."
                 if flagged else f" (all within {100 * tol:g} %).")]
    spreads = []
    for key in sorted({(r["label"], r["n"], r["threads"]) for r in rows
                       if r["code"] != "lammps"}, key=str):
        kes = [r["idle"]["ke_trans"] + r["idle"]["ke_rot"] for r in rows
               if r["code"] != "lammps" and (r["label"], r["n"], r["threads"]) == key]
        flag = any(r.get("agreement") and abs(r["agreement"].get("ke_rel") or 0) > tol
                   for r in rows if (r["label"], r["n"], r["threads"]) == key)
        if flag and len(kes) > 1 and min(kes) > 0:
            spreads.append(f"{key[0]} N={key[1]:,} T={key[2]}: "
                           f"{100 * (max(kes) / min(kes) - 1):.1f} %")
    if spreads:
        lines += ["", "Where KE is flagged, the spread of KE among grainflow's own variants "
                  "(same physics, different summation order), a measure of the chaotic "
                  "divergence of the trajectories: " + "; ".join(spreads) + "."]
    if loaded:
        lines += ["", f"Loaded: {rows[0]['background_load']} busy-loop processes ran for the "
                  "whole of each loaded run of either code; ratio of ratios = (grainflow "
                  "loaded / idle) / (LAMMPS loaded / idle). Load 1-min before: idle run / "
                  "loaded run (read before the busy loops started)."]
    return "\n".join(lines)


def gas_table(rows: list[dict], command: str) -> str:
    """The gas rows in the format of the original issue-2 table (throughput-table markers)."""
    lines = [f"Command: `{command}`", "",
             f"Machine: {platform.node()}, {platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} cores (shared; load varies).", "",
             "| N | phi | threads/ranks | steps | grainflow ordering | "
             "grainflow [particle-steps/s] | "
             "LAMMPS [particle-steps/s] | grainflow / LAMMPS | rebuilds | bytes/particle "
             "(engine) | peak RSS [MB] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["workload"] != "gas" or r["code"] == "lammps":
            continue
        g, lam = r["idle"], r.get("lammps_idle")
        lam_rate = f"{lam['particle_steps_per_s']:.3g}" if lam else "n/a"
        ratio = f"{g['particle_steps_per_s'] / lam['particle_steps_per_s']:.2f}" if lam \
            else "n/a"
        lines.append(f"| {r['n']:,} | {r['phi']} | {r['threads']} | {r['steps']} | "
                     f"{r['code_label']} | {g['particle_steps_per_s']:.3g} | {lam_rate} | "
                     f"{ratio} | {g['neighbor_rebuilds']} | "
                     f"{g['engine_bytes_per_particle']:.0f} | {g['peak_rss_mb']:.0f} |")
    return "\n".join(lines)


def table(rows: list[dict], command: str) -> str:
    """Back-compatible name of :func:`gas_table`."""
    return gas_table(rows, command)


def update_docs(path: Path, text: str, begin: str = BEGIN, end: str = END) -> None:
    """Replace the text between ``begin`` and ``end`` in ``path`` (appending the pair if
    absent)."""
    doc = path.read_text() if path.exists() else f"# Benchmarks\n\n{begin}\n{end}\n"
    if begin not in doc:
        doc += f"\n{begin}\n{end}\n"
    head, rest = doc.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{text}\n{end}{tail}")


# -- main ---------------------------------------------------------------------------------
def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", choices=wl.WORKLOADS, default=list(wl.WORKLOADS))
    ap.add_argument("--n", type=int, nargs="+", default=[10000, 100000, 1000000],
                    help="gas: particle counts")
    ap.add_argument("--phi", type=float, nargs="+", default=[0.1, 0.3],
                    help="gas: solid fractions")
    ap.add_argument("--bed-n", type=int, nargs="+", default=[10000, 100000],
                    help="bed: particle counts")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="grainflow Numba threads = LAMMPS MPI ranks")
    ap.add_argument("--steps", type=int, default=2000,
                    help="gas and bed: timed steps at N = 1e4 (scaled by 1e4 / N, at least 100)")
    ap.add_argument("--builtin-steps", type=int, default=None,
                    help="builtin: timed steps (default: the case's end_time / dt, what "
                         "`grainflow run` runs)")
    ap.add_argument("--warmup", type=int, default=10,
                    help="untimed steps before the timed ones, in both codes")
    ap.add_argument("--variants", nargs="+", default=["default", "best"],
                    help="grainflow settings: default, best, or an ordering name "
                         "(none, cell, morton, morton-kdtree, auto)")
    ap.add_argument("--ordering", nargs="+", default=None,
                    help="older spelling of --variants: ordering names, none = default")
    ap.add_argument("--best-ordering", default="cell",
                    help="the ordering of the best variant (grainflow.ordering.ReorderPolicy)")
    ap.add_argument("--best-every", type=int, default=10,
                    help="reorder every N neighbour-list rebuilds")
    ap.add_argument("--background-load", type=int, nargs="?", const=os.cpu_count() or 1,
                    default=0, metavar="K",
                    help="also measure every run with K busy-loop processes running "
                         "(default K: one per core)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="runs per code, row and load, the codes taking turns; the table "
                         "gives each code's best (all rates kept in the JSON)")
    ap.add_argument("--lammps-bind", nargs="+", choices=["core", "none"], default=["core"],
                    help="LAMMPS ranks: mpirun --bind-to (core: pinned, Open MPI's default); "
                         "several: each is run, the first is the one grainflow is compared "
                         "with")
    ap.add_argument("--pinned", action="store_true",
                    help="also run each grainflow variant pinned: the worker process on "
                         "cores 0 .. T-1 (sched_setaffinity), each OpenMP thread on one "
                         "(OMP_PROC_BIND=true, OMP_PLACES=cores)")
    ap.add_argument("--grainflow-env", nargs="+", default=[], metavar="KEY=VALUE",
                    help="environment variables for the grainflow worker processes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--settle-tol", type=float, default=wl.BedParams.settle_tol,
                    help="bed: settled when (KE + KE_rot) / (N m g d) is below this")
    ap.add_argument("--cache-dir", type=Path, default=Path("/tmp/grainflow_bench_cache"),
                    help="bed: where settled states are cached (.npz keyed by N and parameters)")
    ap.add_argument("--workdir", type=Path, default=None,
                    help="where LAMMPS cases go (default: a temporary folder, removed after)")
    ap.add_argument("--agree-tol", type=float, default=0.05,
                    help="flag contacts or KE differing from LAMMPS by more than this")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per run [s]")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--json", type=Path, default=HERE / "results" / "lammps_comparison.json")
    ap.add_argument("--docs", type=Path, default=HERE.parent / "docs" / "benchmarks.md")
    ap.add_argument("--no-docs", action="store_true", help="do not touch the docs")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    for item in args.grainflow_env:
        if "=" not in item or not item.split("=", 1)[0]:
            ap.error(f"--grainflow-env: expected KEY=VALUE, got {item!r}")
    if args.ordering:
        args.variants = ["default" if o == "none" else o for o in args.ordering]
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.worker is not None:
        print(RESULT_TAG + json.dumps(worker(json.loads(args.worker))), flush=True)
        return 0
    command = "python benchmarks/throughput.py " + " ".join(argv if argv is not None
                                                             else sys.argv[1:])
    use_lammps = not args.no_lammps and shutil.which("lmp") is not None
    if not args.no_lammps and not use_lammps:
        print("lmp not found: grainflow only", file=sys.stderr)
    if max(args.threads) > (os.cpu_count() or 1):
        print(f"warning: {max(args.threads)} threads on {os.cpu_count()} cores",
              file=sys.stderr)
    modes = [0] + ([args.background_load] if args.background_load else [])
    grainflow_env = dict(item.split("=", 1) for item in args.grainflow_env)
    grainflow_codes = [(v, False) for v in args.variants]
    grainflow_codes += [(v, True) for v in args.variants] if args.pinned else []
    rows: list[dict] = []
    out = {"command": command, "machine": machine(), "background_load": args.background_load,
           "lammps_bind": args.lammps_bind, "pinned": args.pinned,
           "grainflow_env": grainflow_env,
           "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "rows": rows}

    def save():
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))

    tmp_ctx = tempfile.TemporaryDirectory(prefix="grainflow_cmp_")
    tmp = Path(tmp_ctx.name)
    work = args.workdir or tmp
    try:
        for cfg, desc in configurations(args, tmp, log=lambda s: print(s, flush=True)):
            n, steps = cfg["n"], cfg["steps"]
            case_dir = work / f"lammps_{cfg['workload']}_n{n}" \
                f"{'_phi%g' % cfg['phi'] if cfg['phi'] else ''}_s{steps}"
            x_digest, dt = wl.digest(desc["x"]), desc["dt"]
            if use_lammps:
                wl.write_lammps(desc, case_dir, steps, args.warmup)
            del desc
            for threads in args.threads:
                runs: dict[str, dict] = {}
                for load in modes:
                    key = "loaded" if load else "idle"
                    trials: dict[str, list[dict]] = {}
                    for _ in range(args.repeats):       # the codes take turns: a slow minute
                        for bind in (args.lammps_bind if use_lammps else []):  # hits both
                            r = run_lammps(case_dir, threads, args.warmup, steps, load,
                                           args.timeout, bind)
                            code = lammps_code(bind, args.lammps_bind)
                            r["label"] = lammps_label(bind, args.lammps_bind)
                            trials.setdefault(code, []).append(r)
                            print(f"[{cfg['label']} N={n} T={threads} {key}] {r['label']} "
                                  f"{r['particle_steps_per_s']:.3g} p-steps/s", flush=True)
                        for variant, pinned in grainflow_codes:
                            spec = {"workload": cfg["workload"], "phi": cfg["phi"],
                                    "seed": cfg["seed"], "state": cfg["state"],
                                    "bed": cfg.get("bed"), "threads": threads,
                                    "variant": variant, "best_ordering": args.best_ordering,
                                    "best_every": args.best_every, "warmup": args.warmup,
                                    "steps": steps,
                                    "cpus": list(range(threads)) if pinned else None}
                            env = dict(grainflow_env, **(PIN_ENV if pinned else {}))
                            r = run_grainflow(spec, load, args.timeout, env)
                            if r["initial_x_digest"] != x_digest:
                                raise RuntimeError(f"{cfg['label']} N={n}: grainflow built a "
                                                   f"different initial state than LAMMPS got")
                            code = variant + ("-pinned" if pinned else "")
                            if pinned:
                                r["label"] += ", pinned"
                            trials.setdefault(code, []).append(r)
                            print(f"[{cfg['label']} N={n} T={threads} {key}] grainflow "
                                  f"{code}: {r['particle_steps_per_s']:.3g} p-steps/s",
                                  flush=True)
                    for code, results in trials.items():  # best of the repeats, all kept
                        best = dict(max(results, key=lambda q: q["particle_steps_per_s"]))
                        best["repeats"] = [q["particle_steps_per_s"] for q in results]
                        runs.setdefault(code, {})[key] = best
                lam = runs.get("lammps", {})
                codes = ([lammps_code(b, args.lammps_bind) for b in args.lammps_bind]
                         if use_lammps else [])
                codes += [v + ("-pinned" if p else "") for v, p in grainflow_codes]
                for code in codes:
                    idle, ld = runs[code]["idle"], runs[code].get("loaded")
                    row = {"workload": cfg["workload"], "label": cfg["label"], "n": n,
                           "phi": cfg["phi"], "threads": threads, "steps": steps,
                           "warmup": args.warmup, "code": code,
                           "code_label": idle["label"], "background_load": args.background_load,
                           "idle": idle, "loaded": ld, "lammps_idle": lam.get("idle"),
                           "lammps_loaded": lam.get("loaded")}
                    if cfg["workload"] == "bed":
                        row["settle"] = cfg["settle"]
                    if code != "lammps" and not code.startswith("lammps-"):
                        row["agreement"] = agreement(idle, lam.get("idle"))
                        row["dt_lammps"] = dt
                        row["same_dt"] = bool(abs(idle["dt"] / dt - 1.0) < 1e-12)
                    if code != "lammps":
                        if ld and lam.get("loaded"):
                            row["ratio_of_ratios"] = (
                                (ld["particle_steps_per_s"] / idle["particle_steps_per_s"])
                                / (lam["loaded"]["particle_steps_per_s"]
                                   / lam["idle"]["particle_steps_per_s"]))
                    rows.append(row)
                save()
            if args.workdir is None:               # large at N = 1e6; keep only with --workdir
                shutil.rmtree(case_dir, ignore_errors=True)
                if cfg["workload"] == "gas":
                    Path(cfg["state"]).unlink(missing_ok=True)
    finally:
        tmp_ctx.cleanup()
    out["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    save()
    text = comparison_table(rows, command, bool(args.background_load), args.agree_tol)
    print(text)
    if not args.no_docs:
        update_docs(args.docs, text, CMP_BEGIN, CMP_END)
        if any(r["workload"] == "gas" for r in rows):
            update_docs(args.docs, gas_table(rows, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
