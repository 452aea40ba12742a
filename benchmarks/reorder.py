"""Phase profile of the spatial reorderings (issue 5) on the HCS box and a non-uniform bed.

For each ordering method the same initial state (random sequential addition, so particles sit
in random memory order: that is ``none``) runs for ``--steps`` steps after a warm-up; the wall
time of each part of ``Simulation.step`` is measured by wrapping ``sim.ensure_neighbors``
(neighbour check, wrap and list build), ``sim.backend._pair_stage`` (contact forces), the fused kernel
``backends.cpu.launchers.euler_pass`` (per-particle force sum, walls, gravity, Euler update and
scan) and
``sim.backend.commit_springs`` (together: particle update), and the reordering hook (its own
counter). The tables in docs/reordering.md were measured before the particle force pass was
fused into the update kernel; there "forces" includes that pass. ``gather_seconds`` is the cache effect alone: one pass that
reads x, v and omega of every listed partner (no arithmetic beyond a sum).

    python benchmarks/reorder.py --n 100000 --phi 0.3 --case uniform --threads 1 --json
    python benchmarks/reorder.py --sweep --n 100000 --steps 200      # the tables of the docs

Cases: ``uniform`` is the throughput HCS box (grainflow.cases.throughput) at solid fraction
phi; ``bed`` is the same periodic cube with its lower third at phi = 0.3 and the rest at
phi = 0.03 (two random fills, concatenated and shuffled; --phi is ignored).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np
from numba import prange

import grainflow.backends.cpu.launchers as launchers_module
from grainflow.cases.throughput import DIAMETER, build, initial_state
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.jit import cpu_launcher
from grainflow.ordering import ReorderPolicy, install, ordering

METHODS = ("none", "cell", "morton", "morton-kdtree", "auto")
WARMUP = 10
CLOCK = time.perf_counter
"""The clock of all timings: wall (default) or, with --clock cpu, process CPU time (all threads
together), which a shared, overloaded machine perturbs less."""


@cpu_launcher
def neighbor_gather(x, v, omega, partners, start):
    """Sum of the partners' x, v, omega over the half list (packed: owner i's partners are
    ``partners[start[i]:start[i + 1]]``): the memory traffic of the pair pass without its
    arithmetic (one per-particle accumulator, no scatter)."""
    n = start.shape[0] - 1
    acc = np.zeros(n)
    for i in prange(n):
        s = 0.0
        for k in range(start[i], start[i + 1]):
            j = partners[k]
            s += x[j, 0] + x[j, 1] + x[j, 2] + v[j, 0] + v[j, 1] + v[j, 2] + omega[j, 0] \
                + omega[j, 1] + omega[j, 2]
        acc[i] = s
    return acc.sum()


def bed_state(n: int, seed: int = 1) -> dict:
    """Periodic cube, lower third at phi 0.3, upper two thirds at 0.03 (n particles in all),
    in random memory order."""
    vol_p = math.pi / 6.0 * DIAMETER ** 3
    length = (n * vol_p / (0.3 / 3 + 0.03 * 2 / 3)) ** (1.0 / 3.0)
    n_low = int(round(n * (0.3 / 3) / (0.3 / 3 + 0.03 * 2 / 3)))
    r = 0.5 * DIAMETER
    per = (True, True, False)
    low = random_fill((0, 0, 0), (length, length, length / 3), np.full(n_low, r), per,
                      seed=seed, max_attempts=100000)
    high = random_fill((0, 0, length / 3), (length, length, length), np.full(n - n_low, r),
                       per, seed=seed + 7, max_attempts=100000)
    x = np.concatenate([low, high])[np.random.default_rng(seed).permutation(n)]
    return {"x": x, "v": gaussian_velocities(n, 1.0, seed=seed + 1), "radius": r,
            "length": length}


SWEEP_CASES = (("uniform", 0.1), ("uniform", 0.3), ("bed", 0.3))
"""The (case, phi) pairs of a ``--sweep`` (phi is ignored by the bed), each at 1 and 2 threads."""


def case_state(case: str, n: int, phi: float, seed: int = 1) -> dict:
    """The initial state of a benchmark case: the bed, or the HCS box at solid fraction phi."""
    return bed_state(n, seed) if case == "bed" else initial_state(n, phi, seed)


def add_case_arguments(ap: argparse.ArgumentParser, steps: int) -> None:
    """The case options shared by the reordering benchmarks."""
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--phi", type=float, default=0.3)
    ap.add_argument("--case", choices=("uniform", "bed"), default="uniform")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=steps)
    ap.add_argument("--every", type=int, default=10, help="reorder every N rebuilds")
    ap.add_argument("--seed", type=int, default=1)


def add_output_arguments(ap: argparse.ArgumentParser) -> None:
    """The output options shared by the reordering benchmarks (one case as JSON, or a sweep)."""
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--sweep", action="store_true",
                    help="uniform phi 0.1 and 0.3 and the bed, threads 1 and 2 (Markdown)")
    ap.add_argument("--out", help="with --sweep: also write all results to this JSON file")


class Timers:
    """Wraps the parts of Simulation.step with wall-clock counters."""

    PHASES = ("neighbors", "forces", "update", "reorder")

    def __init__(self, sim, reorderer=None):
        self.t = dict.fromkeys(self.PHASES, 0.0)
        for obj, name, phase in ((sim, "ensure_neighbors", "neighbors"),
                                 (sim.backend, "_pair_stage", "forces"),
                                 (sim.backend, "commit_springs", "update")):
            setattr(obj, name, self._wrap(getattr(obj, name), phase))
        if reorderer is not None:        # ordering + permute, as the hook calls it
            reorderer._apply = self._wrap(reorderer._apply, "reorder")

    def _wrap(self, fn, phase):
        def timed(*a, **k):
            t0 = CLOCK()
            out = fn(*a, **k)
            self.t[phase] += CLOCK() - t0
            return out
        return timed

    def reset(self):
        self.t = dict.fromkeys(self.PHASES, 0.0)


_ACTIVE: list[Timers] = []
_euler = launchers_module.euler_pass


def _timed_euler(*a, **k):
    t0 = CLOCK()
    out = _euler(*a, **k)
    if _ACTIVE:
        _ACTIVE[0].t["update"] += CLOCK() - t0
    return out


launchers_module.euler_pass = _timed_euler    # the backend calls it by module attribute


AUTO_TRIALS: dict = {}
"""auto's trial settings in these runs (``--trial-rebuilds``, ``--trial-rounds``; default: the
policy's)."""


def run_method(method: str, state: dict, phi: float, threads: int, steps: int, every: int,
               seed: int) -> dict:
    n = state["x"].shape[0]
    sim = build(n, phi, threads, seed, state=state)
    reorderer = None
    if method != "none":
        policy = ReorderPolicy(method, every_rebuilds=every, **AUTO_TRIALS)
        reorderer = install(sim, policy)
    dt = sim.dt
    sim.run(steps=WARMUP, dt=dt)
    timers = Timers(sim, reorderer)
    _ACTIVE[:] = [timers]
    r0 = sim.neighbors.rebuilds
    n0 = reorderer.reorders if reorderer else 0
    step_times = np.empty(steps)
    t_start = CLOCK()
    for k in range(steps):
        t0 = CLOCK()
        sim.step(dt)
        step_times[k] = CLOCK() - t0
    total = CLOCK() - t_start
    _ACTIVE[:] = []
    reorder_s = timers.t["reorder"]
    reorders = (reorderer.reorders - n0) if reorderer else 0
    rebuilds = sim.neighbors.rebuilds - r0
    phases = dict(timers.t)
    phases["other"] = max(0.0, total - sum(phases.values()))
    nl = sim.neighbors
    gather = min(_time(lambda: neighbor_gather(sim.state.x, sim.state.v, sim.state.omega,
                                               nl.partners, nl.start)) for _ in range(5))
    out = {"seconds_per_step": total / steps,
           "phases_seconds_per_step": {k: v / steps for k, v in phases.items()},
           "reorder_share": reorder_s / total, "reorders": reorders, "rebuilds": rebuilds,
           "steps_per_rebuild": steps / max(1, rebuilds), "gather_seconds": gather}
    if method != "none":
        # the cost of one reordering, measured on the final state (best of 3): ordering + permute
        fn = ordering(reorderer.method if method == "auto" else method)
        cutoff = 2.0 * float(sim.state.radius.max()) + sim.skin
        t_order, t_perm = [], []
        for _ in range(3):
            t0 = CLOCK()
            perm = fn(sim.state.x, sim.state.radius, sim.domain, cutoff=cutoff)
            t1 = CLOCK()
            sim.permute(perm)
            t_order.append(t1 - t0)
            t_perm.append(CLOCK() - t1)
        out["reorder_order_seconds"] = min(t_order)
        out["reorder_permute_seconds"] = min(t_perm)
        each = min(o + q for o, q in zip(t_order, t_perm))
        # share at the configured interval in a long run (one reordering per `every` rebuilds)
        out["reorder_seconds_each"] = each
        out["reorder_share_steady"] = each / (each + every * out["steps_per_rebuild"]
                                              * (total - reorder_s) / steps)
    if method == "auto":
        out["auto_choice"] = reorderer.choices[-1]["method"] if reorderer.choices else None
        out["auto_scores"] = reorderer.choices[-1]["scores"] if reorderer.choices else None
        first = reorderer.choices[0]["step"] - WARMUP if reorderer.choices else steps
        later = step_times[max(0, first):]
        out["auto_selected_at_step"] = first
        out["seconds_per_step_after_choice"] = float(later.mean()) if later.size else None
    return out


def _time(fn) -> float:
    t0 = CLOCK()
    fn()
    return CLOCK() - t0


def profile(n: int, phi: float, case: str, threads: int, steps: int, every: int = 10,
            seed: int = 1, methods=METHODS, state: dict | None = None, repeat: int = 1) -> dict:
    if state is None:
        state = case_state(case, n, phi, seed)
    res = {"case": case, "n": n, "phi": phi if case == "uniform" else "0.3 / 0.03",
           "threads": threads, "steps": steps, "every_rebuilds": every, "repeat": repeat,
           "clock": "wall" if CLOCK is time.perf_counter else "cpu", "auto_trials": dict(AUTO_TRIALS),
           "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores (shared)",
           "methods": {}}
    for _ in range(repeat):              # interleaved repetitions; keep each method's fastest
        for m in methods:
            r = run_method(m, state, phi, threads, steps, every, seed)
            old = res["methods"].get(m)
            if old is None or r["seconds_per_step"] < old["seconds_per_step"]:
                if old is not None:
                    r["gather_seconds"] = min(r["gather_seconds"], old["gather_seconds"])
                res["methods"][m] = r
            else:
                old["gather_seconds"] = min(r["gather_seconds"], old["gather_seconds"])
    ms = res["methods"]
    for m, r in ms.items():
        for base in ("none", "cell"):
            if base in ms:
                r[f"speedup_vs_{base}"] = ms[base]["seconds_per_step"] / r["seconds_per_step"]
                r[f"neighbors_speedup_vs_{base}"] = (
                    ms[base]["phases_seconds_per_step"]["neighbors"]
                    / max(1e-12, r["phases_seconds_per_step"]["neighbors"]))
                r[f"gather_speedup_vs_{base}"] = ms[base]["gather_seconds"] / r["gather_seconds"]
    return res


def markdown(res: dict) -> str:
    head = (f"**{res['case']}**, N = {res['n']}, phi = {res['phi']}, threads = {res['threads']}, "
            f"{res['steps']} steps, reorder every {res['every_rebuilds']} rebuilds, best of "
            f"{res['repeat']}, {res['clock']} clock")
    auto = res["methods"].get("auto")
    if auto and auto.get("seconds_per_step_after_choice"):
        best = min(r["seconds_per_step"] for m, r in res["methods"].items() if m != "auto")
        head += (f"; auto chose {auto['auto_choice']} at step {auto['auto_selected_at_step']}, "
                 f"{1e3 * auto['seconds_per_step_after_choice']:.2f} ms/step after the choice "
                 f"({100 * (auto['seconds_per_step_after_choice'] / best - 1):+.1f} % vs the "
                 f"best fixed method)")
    lines = [head, "",
             "| method | s/step | neighbours | forces | update | reorder | other | reorder share "
             "| vs none | vs cell | build vs none | gather [ms] | gather vs none | rebuilds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for m, r in res["methods"].items():
        p = r["phases_seconds_per_step"]
        name = m + (f" ({r['auto_choice']})" if m == "auto" else "")
        share = r.get("reorder_share_steady", r["reorder_share"])
        lines.append(
            f"| {name} | {1e3 * r['seconds_per_step']:.2f} ms | {1e3 * p['neighbors']:.2f} | "
            f"{1e3 * p['forces']:.2f} | {1e3 * p['update']:.2f} | {1e3 * p['reorder']:.2f} | "
            f"{1e3 * p['other']:.2f} | {100 * share:.2f} % | {r['speedup_vs_none']:.3f} | "
            f"{r['speedup_vs_cell']:.3f} | {r['neighbors_speedup_vs_none']:.2f} | "
            f"{1e3 * r['gather_seconds']:.3f} | {r['gather_speedup_vs_none']:.2f} | "
            f"{r['rebuilds']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_case_arguments(ap, steps=200)
    ap.add_argument("--repeat", type=int, default=1,
                    help="interleaved repetitions per method; the fastest is kept")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    add_output_arguments(ap)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall time, or process CPU time of all threads")
    ap.add_argument("--trial-rebuilds", type=int, default=None,
                    help="auto: rebuild cycles per trial window (default: the policy's)")
    ap.add_argument("--trial-rounds", type=int, default=None,
                    help="auto: rounds before the race may drop a candidate (default: policy)")
    a = ap.parse_args(argv)
    AUTO_TRIALS.update({k: v for k, v in (("trial_rebuilds", a.trial_rebuilds),
                                          ("trial_rounds", a.trial_rounds)) if v is not None})
    global CLOCK
    CLOCK = time.perf_counter if a.clock == "wall" else time.process_time
    if "none" not in a.methods or "cell" not in a.methods:
        a.methods = [m for m in METHODS if m in set(a.methods) | {"none", "cell"}]
    if a.sweep:
        allres = []
        for case, phi in SWEEP_CASES:
            state = case_state(case, a.n, phi, a.seed)
            for t in (1, 2):
                res = profile(a.n, phi, case, t, a.steps, a.every, a.seed, a.methods, state,
                              a.repeat)
                allres.append(res)
                print(markdown(res), "\n", flush=True)
        if a.out:
            with open(a.out, "w") as f:
                json.dump(allres, f, indent=1)
        return 0
    res = profile(a.n, a.phi, a.case, a.threads, a.steps, a.every, a.seed, a.methods,
                  repeat=a.repeat)
    print(json.dumps(res, indent=1) if a.json else markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
