"""Is ``auto`` within 3 % of the best fixed ordering (issue 5)? Measured in lockstep.

One simulation per method (the fixed candidates and ``auto``) starts from the same state;
they advance **one step each in turn** (the order of the turn rotates every step), and every
step's wall time is recorded. Reordering does not change the physics (docs/reordering.md), so
step k of every simulation does the same work on the same particles, rebuilds at the same
steps, and differs only in memory layout; and because the steps of the different methods are
interleaved at the 5-50 ms scale, the drift of the machine's speed (+-20 % over about a second
on this virtual machine) falls on all methods alike. Separate runs, as in
``benchmarks/reorder.py``, cannot resolve 3 % here. auto times its trials with
:class:`OwnStepClock` (its own steps only), as it would alone.

Reported for the steps after auto's first decision (its steady state, "end up") and for the
whole run (with its trials): total wall time of auto over that of the best fixed method, with a
95 % confidence interval from the spread of the ratio over ``--blocks`` consecutive blocks of
steps (Student t).

    python benchmarks/reorder_auto.py --n 100000 --phi 0.3 --case uniform --threads 1 --steps 4000
    python benchmarks/reorder_auto.py --n 100000 --case bed --threads 2 --steps 4000 --json
    python benchmarks/reorder_auto.py --sweep --n 100000 --steps 4000 --out auto.json   # docs
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np
from scipy.stats import t as student_t

from grainflow.cases.throughput import build, initial_state
from grainflow.ordering import ORDERINGS, ReorderPolicy, install

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from reorder import (SWEEP_CASES, add_case_arguments, add_output_arguments,  # noqa: E402
                     case_state)

CANDIDATES = ("cell", "morton", "morton-kdtree")


def _warm_up(threads: int) -> None:
    """Compile every kernel and ordering on a small box, so no timed step pays for the JIT."""
    state = initial_state(3000, 0.3, 3)
    sim = build(3000, 0.3, threads, 3, state=state)
    for m in ORDERINGS:
        install(sim, ReorderPolicy(m, every_rebuilds=1))
    sim.run(steps=30, dt=sim.dt)


class OwnStepClock:
    """Wall time [s] spent inside one simulation's own steps. In lockstep the time between two
    of auto's steps holds the other methods' steps; auto's trials must not see them (a
    standalone run's hook-to-hook time is its own step), so auto reads this clock."""

    def __init__(self):
        self.total = 0.0
        self.started: float | None = None

    def __call__(self) -> float:
        running = time.perf_counter() - self.started if self.started is not None else 0.0
        return self.total + running

    def start(self) -> None:
        self.started = time.perf_counter()

    def stop(self) -> None:
        self.total += time.perf_counter() - self.started
        self.started = None


def ratio_with_interval(a: np.ndarray, b: np.ndarray, blocks: int) -> dict:
    """sum(a) / sum(b) over the given steps, and a 95 % interval from the per-block ratios."""
    edges = np.linspace(0, a.size, blocks + 1).astype(int)
    r = np.array([a[i:j].sum() / b[i:j].sum() for i, j in zip(edges[:-1], edges[1:]) if j > i])
    half = (float(student_t.ppf(0.975, r.size - 1) * r.std(ddof=1) / np.sqrt(r.size))
            if r.size > 1 else float("nan"))
    return {"ratio": float(a.sum() / b.sum()), "ci95_half_width": half, "blocks": int(r.size)}


def lockstep(n: int, phi: float, case: str, threads: int, steps: int, every: int = 10,
             seed: int = 1, methods=CANDIDATES, blocks: int = 10, state: dict | None = None,
             twin: str | None = None) -> dict:
    """The lockstep runs (module docstring). ``twin``: also run a second, identical simulation
    of that fixed method (reported as "<method> twin"): the difference of two identical
    configurations is the floor of what this measurement resolves."""
    if state is None:
        state = case_state(case, n, phi, seed)
    _warm_up(threads)
    names = list(methods) + ["auto"] + ([f"{twin} twin"] if twin else [])
    sims, reorderers = {}, {}
    auto_clock = OwnStepClock()
    for m in names:
        sims[m] = build(n, phi, threads, seed, state=state)
        method = m.removesuffix(" twin")
        reorderers[m] = install(sims[m], ReorderPolicy(method, every_rebuilds=every),
                                clock=auto_clock if m == "auto" else time.perf_counter)
    dt = sims[names[0]].dt
    times = {m: np.empty(steps) for m in names}
    t_start = time.perf_counter()
    for k in range(steps):
        for j in range(len(names)):
            m = names[(k + j) % len(names)]
            if m == "auto":
                auto_clock.start()
            t0 = time.perf_counter()
            sims[m].step(dt)
            times[m][k] = time.perf_counter() - t0
            if m == "auto":
                auto_clock.stop()
    wall = time.perf_counter() - t_start
    auto = reorderers["auto"]
    first = auto.choices[0]["step"] if auto.choices else steps
    res = {"case": case, "n": n, "phi": phi if case == "uniform" else "0.3 / 0.03",
           "threads": threads, "steps": steps, "every_rebuilds": every,
           "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
           "wall_seconds": wall, "auto_choices": auto.choices,
           "auto_first_choice_step": first, "methods": {}}
    for m in names:
        res["methods"][m] = {
            "seconds_per_step": float(times[m].mean()),
            "seconds_per_step_after_choice": (float(times[m][first:].mean())
                                              if first < steps else None),
            "rebuilds": sims[m].neighbors.rebuilds, "reorders": reorderers[m].reorders,
            "reorder_seconds": reorderers[m].seconds}
    for base in ("none", "cell"):         # speed-ups over the whole run, with intervals
        if base in times:
            for m in names:
                res["methods"][m][f"speedup_vs_{base}"] = ratio_with_interval(
                    times[base], times[m], blocks)
    if first < steps:
        after = {m: times[m][first:].sum() for m in methods}
        best = min(after, key=after.get)
        res["best_fixed_after_choice"] = best
        res["auto_vs_best_after_choice"] = ratio_with_interval(times["auto"][first:],
                                                               times[best][first:], blocks)
        whole = {m: times[m].sum() for m in methods}
        best_whole = min(whole, key=whole.get)
        res["best_fixed_whole_run"] = best_whole
        res["auto_vs_best_whole_run"] = ratio_with_interval(times["auto"], times[best_whole],
                                                            blocks)
        res["auto_choice_vs_best_after_choice"] = {
            m: ratio_with_interval(times[m][first:], times[best][first:], blocks)
            for m in names if m != "auto"}
        if twin:
            res["twin_vs_original_after_choice"] = ratio_with_interval(
                times[f"{twin} twin"][first:], times[twin][first:], blocks)
    return res


def markdown(res: dict) -> str:
    c = res["auto_choices"]
    head = (f"**{res['case']}**, N = {res['n']}, phi = {res['phi']}, threads = "
            f"{res['threads']}, {res['steps']} steps in lockstep, reorder every "
            f"{res['every_rebuilds']} rebuilds")
    if not c:
        return head + ": auto made no decision within the run"
    d = c[0]
    a, w = res["auto_vs_best_after_choice"], res["auto_vs_best_whole_run"]
    head += (f"; auto chose **{d['method']}** at step {d['step']} after {d['rounds']} rounds"
             f" ({'resolved' if d['resolved'] else 'unresolved'}); after the choice auto / best "
             f"fixed ({res['best_fixed_after_choice']}) = **{a['ratio']:.3f} +- "
             f"{a['ci95_half_width']:.3f}**; whole run, trials included: {w['ratio']:.3f} +- "
             f"{w['ci95_half_width']:.3f} (vs {res['best_fixed_whole_run']})")
    rel = res["auto_choice_vs_best_after_choice"]
    bases = [b for b in ("none", "cell") if f"speedup_vs_{b}" in res["methods"]["auto"]]
    columns = (["method", "ms/step (whole run)", "ms/step after auto's choice",
                "vs best fixed after the choice"]
               + [f"speed-up vs {b} (whole run)" for b in bases] + ["rebuilds", "reorders"])
    lines = [head, "", "| " + " | ".join(columns) + " |", "|---" * len(columns) + "|"]
    for m, r in res["methods"].items():
        q = res["auto_vs_best_after_choice"] if m == "auto" else rel[m]
        ups = "".join(f" {r[f'speedup_vs_{b}']['ratio']:.3f} +- "
                      f"{r[f'speedup_vs_{b}']['ci95_half_width']:.3f} |" for b in bases)
        lines.append(f"| {m} | {1e3 * r['seconds_per_step']:.3f} | "
                     f"{1e3 * r['seconds_per_step_after_choice']:.3f} | {q['ratio']:.3f} +- "
                     f"{q['ci95_half_width']:.3f} |{ups} {r['rebuilds']} | {r['reorders']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_case_arguments(ap, steps=4000)
    ap.add_argument("--blocks", type=int, default=10, help="blocks for the interval")
    ap.add_argument("--methods", nargs="+", default=list(CANDIDATES),
                    choices=("none",) + CANDIDATES, help="fixed methods run beside auto")
    ap.add_argument("--twin", choices=CANDIDATES, help="add an identical second simulation "
                    "of this method (the floor of the measurement)")
    add_output_arguments(ap)
    a = ap.parse_args(argv)
    if a.sweep:
        results = []
        for case, phi in SWEEP_CASES:
            state = case_state(case, a.n, phi, a.seed)
            for threads in (1, 2):
                res = lockstep(a.n, phi, case, threads, a.steps, a.every, a.seed, a.methods,
                               a.blocks, state, twin=a.twin)
                results.append(res)
                print(markdown(res), "\n", flush=True)
                if a.out:
                    with open(a.out, "w") as f:
                        json.dump(results, f, indent=1)
        return 0
    res = lockstep(a.n, a.phi, a.case, a.threads, a.steps, a.every, a.seed, a.methods, a.blocks,
                   twin=a.twin)
    print(json.dumps(res, indent=1) if a.json else markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
