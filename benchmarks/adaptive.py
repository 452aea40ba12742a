"""Time-to-solution of the adaptive Euler/Heun integrator against fixed-step symplectic Euler.

    python benchmarks/adaptive.py --case binary|hcs|bed [--quick] [--json] [--plots DIR]

For each case the fixed scheme is swept over tcoll_ratio 10..400 and the adaptive scheme over
several tolerances; every run is compared with a reference, and cost is counted as force
evaluations and wall seconds of the time loop (set-up excluded, JIT warmed up first).
Prints one JSON object (``--json``) with speedup_at_equal_error (wall time of the fixed scheme
at tcoll_ratio 50 over the adaptive wall time interpolated, log-log, at the same error),
force_evaluation_ratio (same, in force evaluations), error_fixed, error_adaptive and the sweeps;
writes PNG plots (error vs force evaluations, error vs wall time, fixed error vs tcoll_ratio).

Cases:
- binary: head-on pp LSD e = 0.9 (cases/binary.py set-up): error |e' - e| against the exact
  restitution; plus "oblique": MFiX DEM05 sphere on a wall at 15 deg (e = 1, mu = 0.092,
  cases/oblique.py), error max(|vt' - vt_ref| / v0, |w' - w_ref| R / v0) against Heun at a
  fixed t_c / 20000.
- hcs: frictionless e = 0.8, phi = 0.1 (cases/hcs.py build); the gas is equilibrated
  elastically once, then every run cools from the same state; error max_t |T/T_ref - 1| over
  the samples against Heun at a fixed t_c / 400 (the flow is chaotic: see ``noise_floor``,
  the same metric between two references differing only in dt by 2 %).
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

import grainflow as gf
from grainflow.geometry.fill import random_fill
from grainflow.integrators.adaptive import AdaptiveIntegrator

FIXED_RATIOS = (10, 14, 20, 28, 40, 50, 70, 100, 140, 200, 280, 400)


# -- binary ---------------------------------------------------------------------------------------
def binary_pp(scheme, param, restitution=0.9):
    from grainflow.cases import analytic
    r, k, speed = 0.5e-3, 1.0e4, 1.0
    p = gf.LinearSpringDashpot(k_n=k, restitution=restitution)
    ratio = param if scheme == "fixed" else 50.0
    sim = gf.Simulation(gf.Domain((-0.01,) * 3, (0.01,) * 3), [gf.Material("g", 2500.0)],
                        gf.ContactModel(p, p), tcoll_ratio=ratio, threads=1)
    sim.add_particles([[-r, 0, 0], [r, 0, 0]], r, velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    m_eff = 0.5 * sim.state.mass[0]
    e_exact = float(analytic.lsd_restitution(k, m_eff, analytic.lsd_damping_from_restitution(
        k, m_eff, restitution)))
    integ = install(sim, AdaptiveIntegrator(tol=param)) if scheme == "adaptive" else None
    step = sim.step
    n0 = sim.force_evaluations
    t0 = time.perf_counter()
    while 2 * r - (sim.state.x[1, 0] - sim.state.x[0, 0]) >= 0.0:
        step()
    wall = time.perf_counter() - t0
    e = abs(sim.state.v[0, 0] - sim.state.v[1, 0]) / speed
    return {"error": abs(e - e_exact), "evals": sim.force_evaluations - n0, "wall": wall,
            "steps": sim.step_count, "rejected": integ.rejected if integ else 0}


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


def case_binary(quick):
    tols = (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5)
    repeat = 3

    def best(fn, *a):
        runs = [fn(*a) for _ in range(repeat)]
        out = runs[0]
        out["wall"] = min(r["wall"] for r in runs)
        return out

    binary_pp("fixed", 50), binary_pp("adaptive", 1e-3)            # JIT warm-up
    fixed = {q: best(binary_pp, "fixed", q) for q in FIXED_RATIOS}
    adaptive = {t: best(binary_pp, "adaptive", t) for t in tols}
    dense = np.unique(np.round(np.geomspace(10, 400, 25 if quick else 80)))
    nonmono = [(float(q), binary_pp("fixed", float(q))["error"]) for q in dense]
    main = summarize(fixed, adaptive)
    # oblique frictional impact on a wall
    ref = oblique_wall("heun_fixed", 20000)

    def obl_err(o):
        return max(abs(o["vt"] - ref["vt"]) / o["scale"], abs(o["w"] - ref["w"]) * o["radius"]
                   / o["scale"])

    def obl(scheme, p):
        o = best(oblique_wall, scheme, p)
        o["error"] = obl_err(o)
        return o

    ofixed = {q: obl("fixed", q) for q in FIXED_RATIOS}
    oadapt = {t: obl("adaptive", t) for t in tols}
    main["oblique"] = summarize(ofixed, oadapt)
    main["nonmonotonic_fixed"] = nonmono
    return main


# -- hcs --------------------------------------------------------------------------------------------
def case_hcs(quick):
    from grainflow.cases import analytic, hcs
    n = 1000 if quick else 10000
    t_over_tau = 1.0 if quick else 3.0
    phi, e = 0.1, 0.8
    # softer contacts than the validation case (omega_c t_c = 0.005 there): this benchmark
    # compares schemes on one set-up, and 0.04 keeps its sweep affordable
    hcs.CONTACT_FRACTION = 0.04
    threads = None
    elastic = hcs.build(n, phi, 1.0, seed=1, threads=threads)
    elastic.run(time=hcs.EQUILIBRATION_COLLISIONS / hcs.collision_frequency(phi, hcs.T0))
    x0 = elastic.state.x.copy()
    v0 = elastic.state.v - elastic.state.v.mean(axis=0)
    v0 *= math.sqrt(hcs.T0 / (np.mean(np.sum(v0 * v0, axis=1)) / 3.0))
    tau = float(analytic.haff_time_constant(e, phi, hcs.DIAMETER, hcs.T0))
    samples = np.linspace(0.0, t_over_tau * tau, 11)[1:]

    def run(scheme, param):
        sim = hcs.build(n, phi, e, seed=1, threads=threads)
        sim.state.x[:] = x0
        sim.state.v[:] = v0
        sim.neighbors.invalidate()
        tc = min(sim.collision_times().values())
        temps = []
        n0 = sim.force_evaluations
        integ = None
        if scheme == "adaptive":
            integ = install(sim, AdaptiveIntegrator(tol=param))
        elif scheme == "heun_fixed":
            integ = install(sim, AdaptiveIntegrator(dt=tc / param, adaptive=False))
        t0 = time.perf_counter()
        for ts in samples:
            if integ is not None:
                sim.run(time=ts - sim.time)
            else:
                dt = tc / param
                sim.run(steps=max(0, int(round((ts - sim.time) / dt))), dt=dt)
            temps.append(sim.diagnostics()["granular_temperature"])
        wall = time.perf_counter() - t0
        return {"T": np.array(temps), "evals": sim.force_evaluations - n0, "wall": wall,
                "steps": sim.step_count, "rejected": integ.rejected if scheme == "adaptive"
                else 0, "rebuilds": sim.neighbors.rebuilds}

    run("fixed", 10), run("adaptive", 1e-2)                  # warm-up (short: coarse)
    ref = run("heun_fixed", 400)
    ref2 = run("heun_fixed", 392)

    def err(o):
        return float(np.max(np.abs(o["T"] / ref["T"] - 1.0)))

    ratios = (10, 20, 50, 100, 200) if quick else FIXED_RATIOS
    tols = (1e-2, 3e-3, 1e-3, 3e-4) if quick else (1e-2, 3e-3, 1e-3, 3e-4, 1e-4)
    fixed = {}
    for q in ratios:
        o = run("fixed", q)
        o["error"] = err(o)
        fixed[q] = o
    adaptive = {}
    for t in tols:
        o = run("adaptive", t)
        o["error"] = err(o)
        adaptive[t] = o
    out = summarize(fixed, adaptive)
    out["noise_floor"] = err(ref2)
    out["setup"] = {"n": n, "phi": phi, "e": e, "t_over_tau": t_over_tau, "tau_s": tau}
    out["nonmonotonic_fixed"] = [(float(q), fixed[q]["error"]) for q in ratios]
    return out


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
    out["plot"] = plots(a.case, out, a.plots) if a.plots else None
    out["total_wall_s"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps(out, default=float))
    else:
        for k in ("speedup_at_equal_error", "force_evaluation_ratio", "error_fixed",
                  "error_adaptive", "tol_at_equal_error"):
            print(f"{k}: {out[k]}")


if __name__ == "__main__":
    main()
