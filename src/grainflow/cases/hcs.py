"""Homogeneous cooling system (HCS) against Haff's law (VALIDATION.md section 4).

Frictionless LSD spheres in a fully periodic cube, no gravity. The gas is first equilibrated
with elastic collisions (e = 1) for ``EQUILIBRATION_COLLISIONS`` collisions per particle, so that
the pair structure reaches its equilibrium contact value g0 (a random fill starts at g(d) = 1,
which would cool 30 % too slowly at first); then e is switched on and the clock starts. T(t) =
<|c|^2>/3 is compared with T0 / (1 + t/tau)^2, 1/tau = (4/sqrt(pi)) (1 - e^2) phi g0 sqrt(T0) / d
(Haff 1983; Carnahan-Starling g0). k_n is chosen so that a collision lasts a small fraction of the
mean free time (omega_c t_c = ``CONTACT_FRACTION``): soft spheres cool slower than Haff's
hard-sphere law by an amount that grows with it (measured at phi = 0.05, e = 0.9: max deviation
4.6 % at omega_c t_c = 0.02, 1.6 % at 0.005; at phi = 0.1 the gap is larger, 5.2 % at 0.01 for
e = 0.8; benchmarks/hcs_diagnosis.py and docs/validation.md).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.domain import Domain
from ..geometry.fill import gaussian_velocities, random_fill
from ..materials import ContactModel, LinearSpringDashpot, Material
from ..simulation import Simulation
from . import analytic
from .metrics import CaseResult
from .schemes import apply_scheme

DIAMETER = 1.0e-3        # [m]
DENSITY = 2500.0         # [kg/m^3]
T0 = 1.0                 # [m^2/s^2] initial granular temperature
CONTACT_FRACTION = 0.005  # omega_c(T0) * t_c
EQUILIBRATION_COLLISIONS = 4.0
SAMPLES = 31


def collision_frequency(phi: float, temperature: float) -> float:
    """Enskog collision frequency per particle, omega_c = 24 phi g0 sqrt(T) / (sqrt(pi) d) [1/s]."""
    g0 = analytic.carnahan_starling_g0(phi)
    return 24.0 * phi * g0 * math.sqrt(temperature) / (math.sqrt(math.pi) * DIAMETER)


def build(n: int, phi: float, restitution: float, seed: int = 1,
          threads: int | None = None) -> Simulation:
    """The periodic HCS box with n particles at solid fraction phi (velocities at T0)."""
    length = (n * math.pi / 6.0 * DIAMETER ** 3 / phi) ** (1.0 / 3.0)
    mass = DENSITY * math.pi / 6.0 * DIAMETER ** 3
    t_c = CONTACT_FRACTION / collision_frequency(phi, T0)
    k_n = 0.5 * mass * (math.pi / t_c) ** 2          # m_eff = m/2, undamped estimate
    params = LinearSpringDashpot(k_n=k_n, restitution=restitution, friction=0.0)
    sim = Simulation(Domain((0.0,) * 3, (length,) * 3, (True, True, True)),
                     [Material("grain", DENSITY)], ContactModel(params, params),
                     skin=0.1 * DIAMETER, threads=threads, ordering=None)
    x = random_fill((0.0,) * 3, (length,) * 3, np.full(n, 0.5 * DIAMETER),
                    periodic=(True, True, True), seed=seed)
    sim.add_particles(x, 0.5 * DIAMETER,
                      velocities=gaussian_velocities(n, math.sqrt(3.0 * T0), seed=seed + 1))
    return sim


def cool(n: int, phi: float, restitution: float, t_over_tau: float = 3.0, seed: int = 1,
         threads: int | None = None, scheme: str = "euler") -> dict:
    """Equilibrate elastically (symplectic Euler), then cool for t_over_tau Haff times with
    ``scheme``; returns the T(t) curve."""
    elastic = build(n, phi, 1.0, seed, threads)
    dt = None
    t_eq = EQUILIBRATION_COLLISIONS / collision_frequency(phi, T0)
    elastic.run(time=t_eq)
    sim = build(n, phi, restitution, seed, threads)
    sim.fixed_dt = elastic.dt if sim.fixed_dt is None else sim.fixed_dt
    dt = sim.dt
    sim.state.x[:] = elastic.state.x
    v = elastic.state.v - elastic.state.v.mean(axis=0)
    t_start = float(np.mean(np.sum(v * v, axis=1)) / 3.0)
    sim.state.v[:] = v * math.sqrt(T0 / t_start)       # rescale to exactly T0
    sim.neighbors.invalidate()
    tau = float(analytic.haff_time_constant(restitution, phi, DIAMETER, T0))
    times = np.linspace(0.0, t_over_tau * tau, SAMPLES)
    temps = [sim.diagnostics()["granular_temperature"]]
    adaptive = apply_scheme(sim, scheme, norm="relative")
    for t in times[1:]:
        if adaptive is None and scheme == "euler":
            sim.run(steps=max(0, int(round((t - sim.time) / dt))), dt=dt)
        else:
            # the schemes that choose their own steps land on each sample time
            sim.run(time=t - sim.time)
        temps.append(sim.diagnostics()["granular_temperature"])
    return {"t": times, "T": np.array(temps),
            "tau": tau, "dt": dt, "n": n, "phi": phi, "e": restitution, "seed": seed,
            "steps": sim.step_count, "L_over_d": sim.domain.length[0] / DIAMETER}


def measure(quick: bool = True, scheme: str = "euler", threads: int | None = None) -> list:
    """The cooling runs of the case: N = 6000 at phi = 0.05 (L/d = 39.8, the largest N that
    keeps L/d <= 40 at this density), up to 3 tau. Quick mode: e = 0.8 (the one closer to the
    3 % limit: 2.87 % against 0.92 % for e = 0.9 in docs/validation.md); full mode: e = 0.8
    and 0.9, each with two random fills (seeds)."""
    cases = [(6000, 0.05, 0.8, 1)]
    if not quick:
        cases += [(6000, 0.05, 0.9, 1), (6000, 0.05, 0.8, 11), (6000, 0.05, 0.9, 11)]
    return [cool(n, phi, e, seed=seed, threads=threads, scheme=scheme)
            for n, phi, e, seed in cases]


def evaluate(runs: list, perturb: float = 0.0) -> CaseResult:
    """Metrics of measured runs: max over the 31 samples in [0, 3 tau] of |T/T_Haff - 1|,
    tolerance 0.03 (the issue's target). ``perturb`` scales e of the reference by
    (1 + perturb): 2 % on e = 0.8 changes 1 - e^2 by 7 %, i.e. T(3 tau) by about 10 %."""
    res = CaseResult("hcs")
    for out in runs:
        n, phi, e = out["n"], out["phi"], out["e"]
        tau_ref = float(analytic.haff_time_constant(min(e * (1 + perturb), 1.0), phi,
                                                     DIAMETER, T0))
        haff = analytic.haff_temperature(out["t"], T0, tau_ref)
        dev = np.abs(out["T"] / haff - 1.0)
        tag = f"phi={phi} e={e}" + (f" seed={out['seed']}" if out["seed"] != 1 else "")
        res.add(f"N={n} {tag} max |T/T_Haff - 1| (t <= 3 tau)", float(dev.max()), 0.0, 0.03)
        res.curves[tag] = {"t_over_tau": (out["t"] / out["tau"]).tolist(),
                                          "T_over_T0": (out["T"] / T0).tolist(),
                                          "haff": (haff / T0).tolist()}
        res.info[tag] = {"tau_s": out["tau"], "dt_s": out["dt"],
                                        "steps": out["steps"], "L_over_d": out["L_over_d"]}
    return res


def run(quick: bool = True, perturb: float = 0.0, scheme: str = "euler",
        threads: int | None = None) -> CaseResult:
    """Validation case "hcs" (:func:`measure` then :func:`evaluate`)."""
    return evaluate(measure(quick, scheme, threads), perturb)
