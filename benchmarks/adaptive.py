"""Work-precision of the time-stepping schemes against fixed-step symplectic Euler.

    python benchmarks/adaptive.py --case binary|hcs|bed [--quick] [--json] [--plots DIR]

binary follows issue 14's protocol (benchmarks/work_precision.py): every scheme over its
parameter (fixed Euler and euler-free over tcoll_ratio 10 .. 400, the adaptive scheme with and
without its free-flight limit over tolerances 1e-2 .. 1e-5), pp LSD e = 0.5 and 0.9, gaps 0,
0.1 d and 1 d between the surfaces at t = 0, 16 onset phases (8 with --quick); error the mean
|e' - e| over the phases against the exact restitution; cost the force evaluations and the
wall seconds of the time loops (best of 5, 1 with --quick; set-up excluded, JIT warmed);
epsilon* = the fixed t_c / 50 error of the same (e, gap), fixed before the other runs; cost at
epsilon* from a monotone (isotonic, log-log) fit, not extrapolated. The repeats of a row are
interleaved (each round runs every point of the row once; best of the rounds per point), so
the VM's drift over minutes does not favour one scheme. The gap-0 rows are the
control (the collision starts in contact: no free flight, no gain expected). Prints one JSON
object (``--json``) with scheme (the best at the 1 d gap, worst e), speedup_wall_at_eps,
speedup_evals_at_eps, epsilon_star, noise_floor (0: exact reference), resolved,
discriminating, control_gap0_speedup_wall and every row's sweeps.

hcs follows issue 14's cooling-gas protocol (``benchmarks/hcs_protocol.py``: omega_c t_c
0.005 and 0.04, initial states, the collision-averaged restitution of every isolated contact
against its exact two-body outcome, the ensemble T(t) as the secondary error; fixed Euler,
multirate and the adaptive scheme; JSON with speedup_vs_cheapest_passing_fixed).

bed still follows the earlier protocol (fixed t_c / 50 against the adaptive scheme;
docs/adaptive.md):
- bed: frictional (mu = 0.3, e = 0.9) spheres settling under gravity between z walls,
  periodic in x, y; error max_t of |z_cm - z_cm,ref| / d and |KE - KE_ref| / KE_max.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import grainflow as gf  # noqa: E402
from hcs_protocol import case_hcs  # noqa: E402
from grainflow.geometry.fill import random_fill
from grainflow.integrators.adaptive import AdaptiveIntegrator

FIXED_RATIOS = (10, 14, 20, 28, 40, 50, 70, 100, 140, 200, 280, 400)
PROTOCOL_RATIOS = (10, 14, 20, 28, 40, 50, 70, 100, 140, 200, 400)
"""The fixed steps t_c / ratio of issue 14's work-precision curves."""


# -- binary (issue 14's protocol) -------------------------------------------------------------------
BINARY_RADIUS, BINARY_K, BINARY_SPEED, BINARY_DENSITY = 0.5e-3, 1.0e4, 1.0, 2500.0
BINARY_GAPS = (0.0, 0.1, 1.0)           # [diameters] between the surfaces at t = 0
BINARY_RESTITUTIONS = (0.5, 0.9)
TOLERANCES = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5)


def _binary_sim(restitution, gap_m, ratio, integrator):
    r = BINARY_RADIUS
    p = gf.LinearSpringDashpot(k_n=BINARY_K, restitution=restitution)
    sim = gf.Simulation(gf.Domain((-0.02,) * 3, (0.02,) * 3), [gf.Material("g", BINARY_DENSITY)],
                        gf.ContactModel(p, p), tcoll_ratio=ratio, threads=1, ordering=None,
                        integrator=integrator)
    half = r + 0.5 * gap_m
    sim.add_particles([[-half, 0, 0], [half, 0, 0]], r,
                      velocities=[[0.5 * BINARY_SPEED, 0, 0], [-0.5 * BINARY_SPEED, 0, 0]])
    return sim


def _binary_integrator(scheme, param):
    from grainflow.integrators.free_flight import EulerFreeIntegrator
    if scheme == "fixed":
        return None, float(param)
    if scheme == "euler-free":
        return EulerFreeIntegrator(), float(param)
    if scheme == "adaptive":
        return AdaptiveIntegrator(tol=param), 50.0
    if scheme == "adaptive-capped":           # the t_c / 5 cap always (before issue 14)
        return AdaptiveIntegrator(tol=param, free_flight=False), 50.0
    raise ValueError(scheme)


def binary_phases(scheme, param, restitution, gap, phases):
    """One (scheme, parameter) point of the binary case: ``phases`` head-on collisions whose
    initial gap is ``gap`` diameters plus (k + 1/2) / phases of the distance covered in
    t_c / 10 (so the onset falls at every phase of the fixed step, for every tcoll_ratio
    >= 10); gap 0 starts touching (the control: no free flight). Error: mean and max over
    the phases of |e' - e| (e' from the separation velocity, e the exact LSD restitution);
    cost: force evaluations and wall seconds of the time loops (set-up excluded)."""
    from grainflow.cases import analytic
    m = BINARY_DENSITY * 4.0 / 3.0 * math.pi * BINARY_RADIUS ** 3
    m_eff = 0.5 * m
    eta = analytic.lsd_damping_from_restitution(BINARY_K, m_eff, restitution)
    e_exact = float(analytic.lsd_restitution(BINARY_K, m_eff, eta))
    t_c = float(analytic.lsd_collision_time(BINARY_K, m_eff, eta))
    d = 2.0 * BINARY_RADIUS
    errors, evals, wall, steps = [], 0, 0.0, 0
    shifts = [0.0] if gap == 0.0 else [(k + 0.5) / phases * BINARY_SPEED * t_c / 10.0
                                        for k in range(phases)]
    for shift in shifts:
        gap_m = gap * d + shift
        integ, ratio = _binary_integrator(scheme, param)
        sim = _binary_sim(restitution, gap_m, ratio, integ)
        # the contact lasts t_c (LSD); 0.2 t_c more covers a fixed step's lag at ratio 10
        # and leaves little free flight after it (the gap-0 control must not gain from that)
        t_end = gap_m / BINARY_SPEED + 1.2 * t_c
        n0 = sim.force_evaluations
        t0 = time.perf_counter()
        sim.run(time=t_end)
        wall += time.perf_counter() - t0
        evals += sim.force_evaluations - n0
        steps += sim.step_count
        separation = sim.state.x[1, 0] - sim.state.x[0, 0]
        if not separation > d:
            raise RuntimeError(f"binary {scheme} {param}: still in contact at t_end")
        e = abs(sim.state.v[1, 0] - sim.state.v[0, 0]) / BINARY_SPEED
        errors.append(abs(e - e_exact))
    return {"param": param, "error": float(np.mean(errors)), "error_max": float(np.max(errors)),
            "evals": evals, "wall": wall, "steps": steps}


def _interleaved(repeats, fn, points):
    """Best of ``repeats`` wall times per point of ``points`` ((args...) tuples of ``fn``),
    taken in rounds that visit every point once: on this shared VM the speed drifts by up to
    1.6x over minutes, and consecutive repeats of one point would give it one machine state
    and the next point another (the ratios of points in one round are what compare)."""
    runs = [[] for _ in points]
    for _ in range(repeats):
        for k, args in enumerate(points):
            runs[k].append(fn(*args))
    out = []
    for rs in runs:
        o = rs[0]
        o["wall"] = min(r["wall"] for r in rs)
        o["wall_all"] = [r["wall"] for r in rs]
        out.append(o)
    return out


def case_binary(quick):
    """Work-precision of every scheme on the binary collision, per restitution and gap; the
    equal-error target epsilon* is the fixed t_c / 50 mean error of the same (e, gap),
    fixed before the other runs."""
    from work_precision import compare
    ratios = (10, 20, 50, 100, 200) if quick else PROTOCOL_RATIOS
    tols = (1e-2, 1e-3, 1e-4) if quick else TOLERANCES
    phases = 8 if quick else 16
    repeats = 1 if quick else 5
    for scheme, param in (("fixed", 50), ("euler-free", 50), ("adaptive", 1e-3),
                          ("adaptive-capped", 1e-3)):
        binary_phases(scheme, param, 0.9, 1.0, 2)                 # JIT warm-up
    rows = {}
    for e in BINARY_RESTITUTIONS:
        for gap in BINARY_GAPS:
            # epsilon* first: the fixed t_c / 50 error (deterministic), before any other run
            eps = binary_phases("fixed", 50, e, gap, phases)["error"]
            points = ([("fixed", q) for q in ratios] + [("euler-free", q) for q in ratios]
                      + [(sch, t) for sch in ("adaptive", "adaptive-capped") for t in tols])
            done = _interleaved(repeats, binary_phases,
                                [(sch, q, e, gap, phases) for sch, q in points])
            sweeps = {}
            for (sch, _), o in zip(points, done):
                sweeps.setdefault(sch, []).append(o)
            cmp = compare(sweeps["fixed"], {k: v for k, v in sweeps.items() if k != "fixed"},
                          eps)
            fixed_errors = [p["error"] for p in sweeps["fixed"]]
            rows[f"e={e} gap={gap}"] = {
                "restitution": e, "gap_d": gap, "epsilon_star": eps, "noise_floor": 0.0,
                "discriminating": bool(min(fixed_errors) < eps < max(fixed_errors)),
                "schemes": cmp, "sweeps": sweeps}
    # headline: the 1 d gap, the worse restitution, the best scheme there
    head = {}
    for name in ("euler-free", "adaptive", "adaptive-capped"):
        vals = [rows[f"e={e} gap=1.0"]["schemes"][name]["speedup_wall_at_eps"]
                for e in BINARY_RESTITUTIONS]
        head[name] = None if any(v is None for v in vals) else min(vals)
    best = max((k for k in head if head[k] is not None), key=lambda k: head[k], default=None)
    r1 = [rows[f"e={e} gap=1.0"] for e in BINARY_RESTITUTIONS]
    worst = min(r1, key=lambda r: r["schemes"][best]["speedup_wall_at_eps"] or 0) if best \
        else r1[0]
    control = [rows[f"e={e} gap=0.0"]["schemes"][best]["speedup_wall_at_eps"]
               for e in BINARY_RESTITUTIONS] if best else [None]
    return {"scheme": best, "speedup_wall_at_eps": head.get(best),
            "speedup_evals_at_eps": worst["schemes"][best]["speedup_evals_at_eps"]
            if best else None,
            "epsilon_star": worst["epsilon_star"], "noise_floor": 0.0,
            "resolved": all(r["schemes"][best]["resolved"] for r in r1) if best else False,
            "discriminating": all(r["discriminating"] for r in r1),
            "control_gap0_speedup_wall": (max(c for c in control if c is not None)
                                          if any(c is not None for c in control) else None),
            "headline_by_scheme": head, "rows": rows}


def install(sim, integrator):
    """Install ``integrator`` as the scheme of ``sim``; returns it."""
    sim.integrator = integrator
    return integrator


def oblique_wall(scheme, param, theta=15.0):
    d, speed = 5e-3, 3.9
    p = gf.LinearSpringDashpot(k_n=1.72e7, restitution=1.0, friction=0.092,
                               k_t_ratio=1.48e7 / 1.72e7)
    ratio = param if scheme == "fixed" else 50.0
    sim = gf.Simulation(gf.Domain((-0.05,) * 3, (0.05,) * 3), [gf.Material("a", 4000.0)],
                        gf.ContactModel(p, p), walls=[gf.PlaneWall((0, 0, 0), (0, 0, 1.0))],
                        tcoll_ratio=ratio, threads=1)
    th = math.radians(theta)
    sim.add_particles([[0, 0, d / 2]], d / 2,
                      velocities=[[speed * math.sin(th), 0, -speed * math.cos(th)]])
    if scheme == "adaptive":
        integ = install(sim, AdaptiveIntegrator(tol=param))
    elif scheme == "heun_fixed":
        tc = next(v for k, v in sim.collision_times().items() if "wall" in k)
        integ = install(sim, AdaptiveIntegrator(dt=tc / param, adaptive=False))
    else:
        integ = None
    step = sim.step
    n0 = sim.force_evaluations
    started = False
    t0 = time.perf_counter()
    while True:
        step()
        if sim.state.x[0, 2] < d / 2:
            started = True
        elif started:
            break
    wall = time.perf_counter() - t0
    return {"vt": float(sim.state.v[0, 0]), "w": float(np.linalg.norm(sim.state.omega[0])),
            "evals": sim.force_evaluations - n0, "wall": wall, "steps": sim.step_count,
            "rejected": integ.rejected if integ and scheme == "adaptive" else 0,
            "scale": speed, "radius": d / 2}


# -- bed ----------------------------------------------------------------------------------------------
def case_bed(quick):
    n = 300 if quick else 2000
    d = 2e-3
    lx = 0.012 if quick else 0.03
    h = 0.03
    t_end = 0.05 if quick else 0.15
    p = gf.LinearSpringDashpot(k_n=1000.0, restitution=0.9, friction=0.3)
    radius = np.full(n, d / 2)
    x0 = random_fill((0, 0, 0), (lx, lx, h), radius, periodic=(True, True, False), seed=1)
    samples = np.linspace(0, t_end, 11)[1:]

    def build(ratio=50.0):
        dom = gf.Domain((0, 0, 0), (lx, lx, h), (True, True, False))
        sim = gf.Simulation(dom, [gf.Material("glass", 2500.0)], gf.ContactModel(p, p),
                            gravity=(0, 0, -9.81), walls=gf.box_walls((0, 0, 0), (lx, lx, h), axes=(2,)),
                            tcoll_ratio=ratio)
        sim.add_particles(x0, radius)
        return sim

    def run(scheme, param):
        sim = build(param if scheme == "fixed" else 50.0)
        tc = min(sim.collision_times().values())
        integ = None
        if scheme == "adaptive":
            integ = install(sim, AdaptiveIntegrator(tol=param))
        elif scheme == "heun_fixed":
            integ = install(sim, AdaptiveIntegrator(dt=tc / param, adaptive=False))
        zs, kes = [], []
        n0 = sim.force_evaluations
        t0 = time.perf_counter()
        for ts in samples:
            if integ is not None:
                sim.run(time=ts - sim.time)
            else:
                dt = tc / param
                sim.run(steps=max(0, int(round((ts - sim.time) / dt))), dt=dt)
            zs.append(float(sim.state.x[:, 2].mean()))
            kes.append(sim.diagnostics()["kinetic_energy"])
        wall = time.perf_counter() - t0
        return {"z": np.array(zs), "ke": np.array(kes), "evals": sim.force_evaluations - n0,
                "wall": wall, "steps": sim.step_count,
                "rejected": integ.rejected if scheme == "adaptive" else 0}

    run("fixed", 10), run("adaptive", 1e-2)
    ref = run("heun_fixed", 400)
    ref2 = run("heun_fixed", 392)

    def err(o):
        return float(max(np.max(np.abs(o["z"] - ref["z"])) / d,
                         np.max(np.abs(o["ke"] - ref["ke"])) / ref["ke"].max()))

    fixed = {}
    for q in ((10, 20, 50, 100, 200) if quick else FIXED_RATIOS):
        o = run("fixed", q)
        o["error"] = err(o)
        fixed[q] = o
    adaptive = {}
    for t in (1e-2, 3e-3, 1e-3, 3e-4):
        o = run("adaptive", t)
        o["error"] = err(o)
        adaptive[t] = o
    out = summarize(fixed, adaptive)
    out["noise_floor"] = err(ref2)
    out["setup"] = {"n": n, "t_end_s": t_end, "box_m": [lx, lx, h]}
    out["nonmonotonic_fixed"] = [(float(q), o["error"]) for q, o in fixed.items()]
    return out


# -- summary -------------------------------------------------------------------------------------------
def _interp_cost(adaptive, target, key):
    """Cost of the adaptive scheme at error ``target``, log-log interpolation over the
    tolerance sweep (extrapolation is refused: None)."""
    pts = sorted((o["error"], o[key]) for o in adaptive.values() if o["error"] > 0)
    errs = np.log([p[0] for p in pts])
    costs = np.log([p[1] for p in pts])
    lt = math.log(target)
    if lt < errs.min() or lt > errs.max():
        return None
    order = np.argsort(errs)
    return float(math.exp(np.interp(lt, errs[order], costs[order])))


def summarize(fixed, adaptive):
    f50 = fixed[50]
    target = f50["error"]
    wall_a = _interp_cost(adaptive, target, "wall")
    evals_a = _interp_cost(adaptive, target, "evals")
    # the cheapest adaptive run that is at least as accurate as fixed(50)
    ok = [(o["evals"], t, o) for t, o in adaptive.items() if o["error"] <= target]
    best = min(ok, key=lambda z: z[0]) if ok else None
    clean = lambda o: {k: (float(v) if isinstance(v, (float, np.floating)) else v)
                       for k, v in o.items() if not isinstance(v, np.ndarray)}
    return {
        "speedup_at_equal_error": (f50["wall"] / wall_a) if wall_a else None,
        "force_evaluation_ratio": (f50["evals"] / evals_a) if evals_a else None,
        "error_fixed": target,
        "error_adaptive": best[2]["error"] if best else None,
        "tol_at_equal_error": best[1] if best else None,
        "speedup_cheapest_as_accurate": (f50["wall"] / best[2]["wall"]) if best else None,
        "evaluation_ratio_cheapest_as_accurate": (f50["evals"] / best[0]) if best else None,
        "fixed": {str(q): clean(o) for q, o in fixed.items()},
        "adaptive": {str(t): clean(o) for t, o in adaptive.items()},
    }


def plots_binary(out, directory, name="adaptive_binary.png", ylabel="mean |e' - e|",
                 cost=("wall", "evals")):
    """Work-precision plots of the binary (or cooling-gas) case: error against wall time and
    against force evaluations, one panel per row ((e, gap) or omega_c t_c), every scheme,
    epsilon* marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(directory, exist_ok=True)
    rows = out["rows"]
    fig, axes = plt.subplots(2, len(rows), figsize=(3.6 * len(rows), 7), squeeze=False)
    marks = {"fixed": "o-", "euler-free": "^-", "adaptive": "s-", "adaptive-capped": "x--",
             "multirate-25": "v-", "multirate-50": "d-"}
    for col, (label, row) in enumerate(rows.items()):
        for k, key in enumerate(cost):
            ax = axes[k][col]
            for scheme, pts in row["sweeps"].items():
                pts = [p for p in pts if p["error"] > 0]
                if pts:
                    ax.loglog([p[key] for p in pts], [p["error"] for p in pts],
                              marks.get(scheme, ".-"), label=scheme, ms=4)
            ax.axhline(row["epsilon_star"], color="grey", lw=0.6)
            ax.set_title(label, fontsize=9)
            ax.set_xlabel({"wall": "wall time [s]", "evals": "force evaluations",
                           "updates": "particle updates"}[key])
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=6)
    fig.tight_layout()
    path = os.path.join(directory, name)
    fig.savefig(path, dpi=100)
    return path


def plots(name, out, directory):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    os.makedirs(directory, exist_ok=True)
    subs = [(name, out)] + ([("oblique", out["oblique"])] if "oblique" in out else [])
    fig, axes = plt.subplots(len(subs), 3, figsize=(14, 4 * len(subs)), squeeze=False)
    for row, (label, o) in zip(axes, subs):
        for k, key in enumerate(("evals", "wall")):
            ax = row[k]
            for scheme, mark in (("fixed", "o-"), ("adaptive", "s-")):
                pts = [(v[key], v["error"]) for v in o[scheme].values()]
                ax.loglog(*zip(*pts), mark, label=scheme + (" (tcoll_ratio)" if scheme ==
                                                               "fixed" else " (tol)"))
                for p_name, v in o[scheme].items():
                    ax.annotate(p_name, (v[key], v["error"]), fontsize=6)
            ax.axhline(o["error_fixed"], color="grey", lw=0.5)
            ax.set_xlabel("force evaluations" if key == "evals" else "wall time [s]")
            ax.set_ylabel("error")
            ax.set_title(f"{label}: error vs {'force evaluations' if key == 'evals' else 'wall time'}")
            ax.legend(fontsize=7)
        ax = row[2]
        nm = out.get("nonmonotonic_fixed") if label == name else \
            [(float(q), v["error"]) for q, v in o["fixed"].items()]
        ax.loglog(*zip(*nm), ".-")
        if "noise_floor" in out and label == name:
            ax.axhline(out["noise_floor"], color="r", lw=0.8, label="noise floor (ref vs ref)")
            ax.legend(fontsize=7)
        ax.set_xlabel("tcoll_ratio")
        ax.set_ylabel("error (fixed Euler)")
        ax.set_title(f"{label}: fixed-step error vs tcoll_ratio")
    fig.tight_layout()
    path = os.path.join(directory, f"adaptive_{name}.png")
    fig.savefig(path, dpi=110)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("binary", "hcs", "bed"), required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plots", default=os.path.join(os.path.dirname(__file__), "..", "docs"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    out = {"binary": case_binary, "hcs": case_hcs, "bed": case_bed}[a.case](a.quick)
    out["case"] = a.case
    out["quick"] = a.quick
    out["command"] = " ".join(["python", "benchmarks/adaptive.py"] + (argv or sys.argv[1:]))
    out["threads"] = __import__("numba").get_num_threads()
    if a.plots:
        out["plot"] = (plots_binary(out, a.plots) if a.case == "binary" else
                       plots_binary(out, a.plots, "adaptive_hcs.png", "mean |e' - e'_exact|",
                                    ("wall", "updates")) if a.case == "hcs" else
                       plots(a.case, out, a.plots))
    out["total_wall_s"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps(out, default=float))
    else:
        keys = (("scheme", "speedup_wall_at_eps", "speedup_evals_at_eps", "epsilon_star",
                 "resolved", "discriminating", "control_gap0_speedup_wall")
                if a.case == "binary" else
                ("scheme", "speedup_wall_at_eps", "speedup_evals_at_eps", "epsilon_star",
                 "noise_floor", "resolved", "discriminating",
                 "speedup_vs_cheapest_passing_fixed") if a.case == "hcs" else
                ("speedup_at_equal_error", "force_evaluation_ratio", "error_fixed",
                 "error_adaptive", "tol_at_equal_error"))
        for k in keys:
            print(f"{k}: {out[k]}")


if __name__ == "__main__":
    main()
