"""Issue 14's cooling-gas protocol for ``benchmarks/adaptive.py --case hcs``.

Set-up: frictionless LSD spheres (e = 0.8, d = 1 mm) in a periodic cube at phi = 0.1, k_n set
so that omega_c(T0) t_c = 0.005 and 0.04 (``grainflow.cases.hcs``); ``states`` initial states
(seeds), each equilibrated elastically for 4 collisions per particle and rescaled to T0, then
cooled for ``taus`` Haff times by every scheme from the same state.

Error (primary): the collision-averaged restitution. Every pair contact of a run is logged
(:mod:`contact_log`) with its normal relative velocity at onset and at separation; the
error of a point is the mean of |e' - e'_exact| over the isolated contacts (no third
particle touched either one during the contact; multi-body contacts change e' in exact
dynamics too) of all states, e'_exact the exact two-body outcome of the same approach
(:func:`contact_log.collision_restitutions`: e for a head-on contact). The reference is
exact, so the noise floor is the statistical one: the half-width of the 95 % interval of
that mean (1.96 s / sqrt(m)) at fixed t_c / 50. Also reported: the signed mean e' -
e'_exact and the numbers of contacts. Secondary: the ensemble temperature T(t), against a reference at the finest
fixed step; its noise floor is a second reference with another dt and other seeds (max over
the samples of |T_ref2 / T_ref - 1|, with a bootstrap 95 % interval over the states).

Cost: wall seconds of uninstrumented runs of the same trajectories (the log splits runs of
steps into one backend call per step, by the compiled loop's own rules; every scheme is
deterministic, so the timed run repeats the logged one: checked on the first state by
comparing the end states bitwise, ``timed_run_is_logged_trajectory``), summed over the states,
best of ``repeats`` interleaved rounds; force evaluations; particle updates.
epsilon* is the fixed t_c / 50 error, measured first; a scheme's cost at epsilon* from the
isotonic log-log fit (``work_precision.compare``), and against the cheapest fixed step whose
error passes the gate epsilon* + 2 x noise floor (``speedup_vs_cheapest_passing_fixed``;
differences below twice the noise floor do not count); ``speedup_updates_at_eps`` compares
particle updates (the multirate scheme's force evaluations are sub-steps of its active set).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from contact_log import ContactLog, collision_restitutions, record_fixed_runs, record_substeps
from work_precision import compare, cost_at

import grainflow as gf  # noqa: F401  (the package's JIT set-up)
from grainflow.cases import analytic, hcs
from grainflow.integrators.adaptive import AdaptiveIntegrator
from grainflow.integrators.multirate import MultirateIntegrator

PHI, RESTITUTION = 0.1, 0.8
CONTACT_FRACTIONS = (0.005, 0.04)
SAMPLES_PER_TAU = 10


class _Fraction:
    """``hcs.CONTACT_FRACTION`` set for the builds inside the block."""

    def __init__(self, value):
        self.value = value

    def __enter__(self):
        self.old = hcs.CONTACT_FRACTION
        hcs.CONTACT_FRACTION = self.value

    def __exit__(self, *exc):
        hcs.CONTACT_FRACTION = self.old


def initial_state(n, seed, fraction, threads=None):
    """The elastically equilibrated state of ``seed`` at T0 (positions, velocities)."""
    with _Fraction(fraction):
        elastic = hcs.build(n, PHI, 1.0, seed=seed, threads=threads)
    elastic.run(time=hcs.EQUILIBRATION_COLLISIONS / hcs.collision_frequency(PHI, hcs.T0))
    v = elastic.state.v - elastic.state.v.mean(axis=0)
    v *= math.sqrt(hcs.T0 / (np.mean(np.sum(v * v, axis=1)) / 3.0))
    return elastic.state.x.copy(), v, elastic.state.id.copy()


def law_constants(fraction):
    """(k_n [N/m], eta_n [kg/s], m_eff [kg], t_c [s]) of the pair law as ``hcs.build``
    sets it for omega_c t_c = ``fraction``."""
    mass = hcs.DENSITY * math.pi / 6.0 * hcs.DIAMETER ** 3
    t_c = fraction / hcs.collision_frequency(PHI, hcs.T0)
    k_n = 0.5 * mass * (math.pi / t_c) ** 2
    eta = float(analytic.lsd_damping_from_restitution(k_n, 0.5 * mass, RESTITUTION))
    return k_n, eta, 0.5 * mass, float(analytic.lsd_collision_time(k_n, 0.5 * mass, eta))


def one_run(n, state, seed, fraction, scheme, param, samples, log=False, threads=None,
            substeps=25):
    """One cooling run of ``scheme`` (fixed / multirate: ``param`` the tcoll_ratio of the
    (fine) step; adaptive: the tolerance) from ``state``; returns T at ``samples``, cost and,
    with ``log``, the contacts."""
    x0, v0, ids = state
    with _Fraction(fraction):
        sim = hcs.build(n, PHI, RESTITUTION, seed=seed, threads=threads)
    sim.state.x[:] = x0
    sim.state.v[:] = v0
    sim.neighbors.invalidate()
    t_c = min(sim.collision_times().values())
    integ = None
    if scheme == "fixed":
        sim.fixed_dt = t_c / param
    elif scheme.startswith("multirate"):
        sim.fixed_dt = t_c / param
        integ = MultirateIntegrator(dt=t_c / param, substeps=substeps)
        sim.integrator = integ
    elif scheme == "adaptive":
        integ = AdaptiveIntegrator(tol=param)
        sim.integrator = integ
    else:
        raise ValueError(scheme)
    contact_log = None
    stop = None
    if log:
        # every step logged: runs of steps split into one call each, by the compiled
        # loop's own rules (the same rebuild schedule, hence the same trajectory)
        contact_log = ContactLog(sim)
        record_fixed_runs(sim.backend, contact_log)
        if isinstance(integ, MultirateIntegrator):
            record_substeps(sim.backend, contact_log)
        contact_log()
        stop = contact_log
    temps = []
    n0 = sim.force_evaluations
    t0 = time.perf_counter()
    for ts in samples:
        sim.advance_to(ts, should_stop=stop)
        temps.append(sim.diagnostics()["granular_temperature"])
    wall = time.perf_counter() - t0
    updates = (integ.particle_updates if isinstance(integ, MultirateIntegrator)
               else sim.step_count * n)
    out = {"param": param, "T": np.array(temps), "wall": wall,
           "evals": sim.force_evaluations - n0, "steps": sim.step_count,
           "updates": updates, "end_x": sim.state.x.copy(), "end_id": sim.state.id.copy()}
    if isinstance(integ, MultirateIntegrator):
        out["active_fraction"] = integ.diagnostics()["active_fraction"]
        out["redos"] = integ.redos
    if contact_log is not None:
        out["contacts"] = contact_log.contacts()
    return out


def restitution_error(contacts, fraction):
    """(mean |e' - e'_exact| over the isolated contacts, its 95 % half-width, signed mean,
    contacts, isolated contacts) (:func:`contact_log.collision_restitutions`)."""
    m = contacts.shape[0]
    k_n, eta, m_eff, t_c = law_constants(fraction)
    e_s, e_x = collision_restitutions(contacts, hcs.DIAMETER, k_n, eta, m_eff, t_c)
    ok = np.isfinite(e_s) & np.isfinite(e_x)
    dev = e_s[ok] - e_x[ok]
    if dev.size < 2:
        return math.nan, math.nan, math.nan, m, int(dev.size)
    half = 1.96 * float(np.std(np.abs(dev), ddof=1)) / math.sqrt(dev.size)
    return float(np.mean(np.abs(dev))), half, float(np.mean(dev)), m, int(dev.size)


def _same_end(a, b):
    """The end states of two runs of one trajectory agree bitwise (rows matched by id)."""
    oa, ob = np.argsort(a["end_id"]), np.argsort(b["end_id"])
    return bool(np.array_equal(a["end_x"][oa], b["end_x"][ob]))


def _bootstrap_max_dev(t_a, t_b, rng, rounds=400):
    """Max over samples of |mean T_a / mean T_b - 1| and its bootstrap 95 % upper bound,
    states resampled with replacement (each (states, samples) arrays)."""
    dev = float(np.max(np.abs(t_a.mean(0) / t_b.mean(0) - 1.0)))
    k = t_a.shape[0]
    boots = []
    for _ in range(rounds):
        ia, ib = rng.integers(0, k, k), rng.integers(0, t_b.shape[0], t_b.shape[0])
        boots.append(np.max(np.abs(t_a[ia].mean(0) / t_b[ib].mean(0) - 1.0)))
    return dev, float(np.quantile(boots, 0.95))


def _stderr(msg):
    print(msg, file=sys.stderr, flush=True)


def contact_row(n, fraction, states, taus, ratios, mr_ratios, tols, repeats, threads=None,
                mr_substeps=(25,), progress=_stderr):
    """Every scheme on one omega_c t_c (module docstring)."""
    e = law_constants(fraction)
    tau = float(analytic.haff_time_constant(RESTITUTION, PHI, hcs.DIAMETER, hcs.T0))
    samples = np.linspace(0.0, taus * tau, int(round(SAMPLES_PER_TAU * taus)) + 1)[1:]
    seeds = list(range(1, states + 1))
    init = {s: initial_state(n, s, fraction, threads) for s in seeds}
    points = ([("fixed", q, 25) for q in ratios]
              + [(f"multirate-{k}", q, k) for k in mr_substeps for q in mr_ratios]
              + [("adaptive", t, 25) for t in tols])
    # errors (logged runs), epsilon* = fixed t_c / 50 first
    logged = {}
    order = [p for p in points if p[:2] == ("fixed", 50)] + \
            [p for p in points if p[:2] != ("fixed", 50)]
    for scheme, param, sub in order:
        runs = [one_run(n, init[s], s, fraction, scheme, param, samples, log=True,
                        threads=threads, substeps=sub) for s in seeds]
        contacts = np.concatenate([r["contacts"] for r in runs])
        err, half, bias, m, m_iso = restitution_error(contacts, fraction)
        logged[(scheme, param)] = {"runs": runs, "error": err, "half": half, "bias": bias,
                                   "contacts": m, "isolated": m_iso}
        progress(f"  omega_c t_c {fraction}: {scheme} {param}: error {err:.3e} (+-{half:.1e}), "
                 f"bias {bias:+.2e}, {m} contacts ({m_iso} isolated)")
    # cost: uninstrumented runs, interleaved rounds
    walls = {(s_, p_): [math.inf] * states for s_, p_, _ in points}
    same = {}
    for _ in range(repeats):
        for scheme, param, sub in points:
            for k, s in enumerate(seeds):
                r = one_run(n, init[s], s, fraction, scheme, param, samples,
                            threads=threads, substeps=sub)
                walls[(scheme, param)][k] = min(walls[(scheme, param)][k], r["wall"])
                if k == 0 and (scheme, param) not in same:
                    same[(scheme, param)] = _same_end(r, logged[(scheme, param)]["runs"][0])
                    if not same[(scheme, param)]:
                        progress(f"  WARNING {scheme} {param}: the timed run's end state is not "
                                 f"the logged run's (error from the logged run)")
        progress(f"  omega_c t_c {fraction}: timing round done")
    sweeps = {}
    for scheme, param, sub in points:
        L_ = logged[(scheme, param)]
        runs = L_["runs"]
        o = {"param": param, "error": L_["error"], "error_half_width": L_["half"],
             "signed_bias": L_["bias"], "contacts": L_["contacts"], "isolated": L_["isolated"],
             "wall": float(sum(walls[(scheme, param)])),
             "evals": int(sum(r["evals"] for r in runs)),
             "updates": int(sum(r["updates"] for r in runs)),
             "steps": int(sum(r["steps"] for r in runs)),
             "timed_run_is_logged_trajectory": same[(scheme, param)]}
        if "active_fraction" in runs[0]:
            o["active_fraction"] = float(np.mean([r["active_fraction"] for r in runs]))
            o["redos"] = int(sum(r["redos"] for r in runs))
        sweeps.setdefault(scheme, []).append(o)
    eps = logged[("fixed", 50)]["error"]
    noise = logged[("fixed", 50)]["half"]
    cmp = compare(sweeps["fixed"], {k: v for k, v in sweeps.items() if k != "fixed"}, eps)
    # the gate: epsilon*, differences below twice the noise floor not counted
    gate = eps + 2.0 * noise
    passing = [p for p in sweeps["fixed"] if p["error"] <= gate]
    cheapest = min(passing, key=lambda p: p["wall"])
    base_updates, _ = cost_at(sweeps["fixed"], eps, "updates")
    for name, pts in sweeps.items():
        if name == "fixed":
            continue
        best = [p for p in pts if p["error"] <= gate]
        cmp[name]["speedup_vs_cheapest_passing_fixed"] = (
            cheapest["wall"] / min(p["wall"] for p in best) if best else None)
        updates, _ = cost_at(pts, eps, "updates")
        cmp[name]["speedup_updates_at_eps"] = (base_updates / updates
                                               if (updates and base_updates) else None)
    # secondary: the ensemble T(t)
    finest = max(ratios)
    t_ref = np.array([r["T"] for r in logged[("fixed", finest)]["runs"]])
    seeds2 = [s + 100 for s in seeds]
    ref2 = np.array([one_run(n, initial_state(n, s, fraction, threads), s, fraction, "fixed",
                             0.95 * finest, samples, threads=threads)["T"]
                     for s in seeds2])
    rng = np.random.default_rng(1)
    t_noise, t_noise_hi = _bootstrap_max_dev(ref2, t_ref, rng)
    for name, pts in sweeps.items():
        for p in pts:
            t_s = np.array([r["T"] for r in logged[(name, p["param"])]["runs"]])
            p["T_error"], p["T_error_hi95"] = _bootstrap_max_dev(t_s, t_ref, rng)
    return {"omega_c_t_c": fraction, "law_k_eta_meff_tc": e, "epsilon_star": eps,
            "noise_floor": noise, "resolved_above_noise": bool(eps > 2.0 * noise),
            "discriminating": bool(min(p["error"] for p in sweeps["fixed"]) < eps
                                   < max(p["error"] for p in sweeps["fixed"])),
            "gate": gate, "cheapest_passing_fixed": cheapest["param"], "schemes": cmp,
            "T_reference_ratio": finest, "T_noise_floor": t_noise,
            "T_noise_floor_hi95": t_noise_hi, "tau_s": tau, "samples_s": samples.tolist(),
            "sweeps": sweeps}


def case_hcs(quick, threads=None, progress=_stderr):
    """The protocol's rows (module docstring). Full: N = 1e4, 16 states, 3 tau, the issue's
    eleven ratios, multirate with 25 and 50 sub-steps, adaptive 1e-2 .. 1e-5, best of 3
    rounds (days on the 2-core machine). Quick (about 20 minutes there): N = 1,000, fixed
    t_c / (10, 20, 50, 100), multirate (25 and 50 sub-steps) at (20, 50, 100), best of 3
    rounds;
    omega_c t_c = 0.04: 4 states, 1 tau, adaptive at (1e-3, 1e-4); 0.005: 2 states, 0.5
    tau, no adaptive runs (its logged runs, one Python call per step, would take most of
    an hour)."""
    if quick:
        common = {"n": 1000, "ratios": (10, 20, 50, 100), "mr_ratios": (20, 50, 100),
                  "repeats": 3, "mr_substeps": (25, 50)}
        cfgs = {0.005: {**common, "states": 2, "taus": 0.5, "tols": ()},
                0.04: {**common, "states": 4, "taus": 1.0, "tols": (1e-3, 1e-4)}}
    else:
        full = {"n": 10000, "states": 16, "taus": 3.0,
                "ratios": (10, 14, 20, 28, 40, 50, 70, 100, 140, 200, 400),
                "mr_ratios": (20, 28, 40, 50, 70, 100, 140, 200),
                "tols": (1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5), "repeats": 3,
                "mr_substeps": (25, 50)}
        cfgs = {f: full for f in CONTACT_FRACTIONS}
    rows = {}
    for fraction in CONTACT_FRACTIONS:
        rows[f"omega_c t_c={fraction}"] = contact_row(fraction=fraction, threads=threads,
                                                      progress=progress, **cfgs[fraction])
        rows[f"omega_c t_c={fraction}"]["setup"] = {**cfgs[fraction], "phi": PHI,
                                                    "e": RESTITUTION}
    head = {}
    names = set.intersection(*(set(r["schemes"]) for r in rows.values()))
    for name in sorted(names):
        vals = [r["schemes"][name]["speedup_wall_at_eps"] for r in rows.values()]
        head[name] = None if any(v is None for v in vals) else min(vals)
    best = max((k for k in head if head[k] is not None), key=lambda k: head[k], default=None)
    worst = min(rows.values(), key=lambda r: (r["schemes"][best]["speedup_wall_at_eps"] or 0)
                if best else 0)
    return {"scheme": best, "speedup_wall_at_eps": head.get(best),
            "speedup_evals_at_eps": worst["schemes"][best]["speedup_evals_at_eps"]
            if best else None,
            "speedup_vs_cheapest_passing_fixed": min(
                (r["schemes"][best]["speedup_vs_cheapest_passing_fixed"] or 0)
                for r in rows.values()) if best else None,
            "epsilon_star": worst["epsilon_star"], "noise_floor": worst["noise_floor"],
            "resolved": all(r["schemes"][best]["resolved"] and r["resolved_above_noise"]
                            for r in rows.values()) if best else False,
            "discriminating": all(r["discriminating"] for r in rows.values()),
            "headline_by_scheme": head, "rows": rows}


def equal_dt_cost(n, fraction, states, taus, ratio=50, substeps=(25, 50), repeats=3,
                  threads=None, progress=_stderr):
    """Wall seconds of fixed Euler and the multirate scheme at the same fine step t_c /
    ``ratio`` over the protocol's cooling runs (uninstrumented; best of ``repeats``
    interleaved rounds, summed over the states). At the same dt the multirate scheme's
    collision error is fixed Euler's (the quick protocol's rows: equal within the noise
    floor at every ratio), so this is the cost at equal error, at sizes where logging
    every contact would take hours."""
    tau = float(analytic.haff_time_constant(RESTITUTION, PHI, hcs.DIAMETER, hcs.T0))
    samples = np.linspace(0.0, taus * tau, max(2, int(round(SAMPLES_PER_TAU * taus))) + 1)[1:]
    seeds = list(range(1, states + 1))
    init = {s: initial_state(n, s, fraction, threads) for s in seeds}
    points = [("fixed", 25)] + [(f"multirate-{k}", k) for k in substeps]
    walls = {p: [math.inf] * states for p, _ in points}
    extra = {}
    for _ in range(repeats):
        for name, sub in points:
            for k, s in enumerate(seeds):
                r = one_run(n, init[s], s, fraction, name, ratio, samples,
                            threads=threads, substeps=sub)
                walls[name][k] = min(walls[name][k], r["wall"])
                if "active_fraction" in r:
                    extra.setdefault(name, []).append(r["active_fraction"])
        progress(f"  equal-dt cost omega_c t_c {fraction}: round done")
    base = sum(walls["fixed"])
    return {"omega_c_t_c": fraction, "n": n, "states": states, "taus": taus, "ratio": ratio,
            "wall_s": {k: sum(v) for k, v in walls.items()},
            "speedup": {k: base / sum(v) for k, v in walls.items() if k != "fixed"},
            "active_fraction": {k: float(np.mean(v)) for k, v in extra.items()}}


def main(argv=None):
    import argparse
    import json
    ap = argparse.ArgumentParser(description="cooling-gas cost of the multirate scheme at "
                                             "equal dt (equal_dt_cost)")
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--fraction", type=float, nargs="+", default=list(CONTACT_FRACTIONS))
    ap.add_argument("--states", type=int, default=2)
    ap.add_argument("--taus", type=float, nargs="+", default=[0.25, 1.0])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    taus = a.taus if len(a.taus) == len(a.fraction) else a.taus[:1] * len(a.fraction)
    out = {"command": "python benchmarks/hcs_protocol.py " + " ".join(argv or sys.argv[1:]),
           "rows": [equal_dt_cost(a.n, f, a.states, t, repeats=a.repeats)
                    for f, t in zip(a.fraction, taus)]}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
