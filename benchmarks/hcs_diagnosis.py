"""Why the homogeneous cooling case misses Haff's law by 5-7 % (docs/validation.md).

Three measurements, each printed as one JSON object:

    python benchmarks/hcs_diagnosis.py dissipation [--contact-fraction 0.04]
        energy lost in a frictionless LSD collision (e = 0.8) at the HCS time step, divided by
        the hard-sphere loss (m/4)(1 - e^2) g_n^2, against the impact parameter b/d, averaged
        over random start phases relative to the step grid;
    python benchmarks/hcs_diagnosis.py collision-rate [--contact-fraction 0.04]
        collision rate of the elastic gas (N = 1e4, phi = 0.1) from the mean contact count,
        2 <contacts> / (N t_c), divided by Enskog's 24 phi g0 sqrt(T) / (sqrt(pi) d);
    python benchmarks/hcs_diagnosis.py deviation --contact-fraction F --n N --phi PHI --e E
        max |T/T_Haff - 1| over [0, 3 tau] (the validation metric) for other contact stiffness
        (omega_c t_c = F), sizes and densities.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import grainflow as gf
from grainflow.cases import analytic, hcs
from grainflow.physics.lsd import lsd_collision_time


def _k_n(fraction: float) -> float:
    mass = hcs.DENSITY * math.pi / 6.0 * hcs.DIAMETER ** 3
    t_c = fraction / hcs.collision_frequency(0.1, hcs.T0)
    return 0.5 * mass * (math.pi / t_c) ** 2


def dissipation(fraction: float, restitution: float = 0.8, speed: float = 2.0,
                phases: int = 12) -> dict:
    mass = hcs.DENSITY * math.pi / 6.0 * hcs.DIAMETER ** 3
    k_n = _k_n(fraction)
    dt = lsd_collision_time(k_n, mass / 2, 1.0) / 50.0     # the HCS case's dt (elastic t_c / 50)
    params = gf.LinearSpringDashpot(k_n=k_n, restitution=restitution)
    rng = np.random.default_rng(0)
    d, r = hcs.DIAMETER, 0.5 * hcs.DIAMETER
    out = {}
    for b in (0.0, 0.25, 0.5, 0.75, 0.9):
        ratios = []
        for phase in rng.uniform(0.0, 1.0, phases):
            sim = gf.Simulation(gf.Domain((-0.01,) * 3, (0.01,) * 3), [gf.Material("g", hcs.DENSITY)],
                                gf.ContactModel(params), threads=1, dt=dt)
            x0 = d * math.sqrt(1 - b * b) + phase * speed * dt
            sim.add_particles([[-x0 / 2, -b * d / 2, 0], [x0 / 2, b * d / 2, 0]], r,
                              velocities=[[speed / 2, 0, 0], [-speed / 2, 0, 0]])
            e0 = sim.diagnostics()["kinetic_energy"]
            touched = False
            for _ in range(1_000_000):
                sim.step()
                gap = np.linalg.norm(sim.state.x[1] - sim.state.x[0]) - d
                touched = touched or gap < 0
                if touched and gap > 0:
                    break
            loss = e0 - sim.diagnostics()["kinetic_energy"]
            g_n = speed * math.sqrt(1 - b * b)
            ratios.append(loss / (mass / 4 * (1 - restitution ** 2) * g_n ** 2))
        out[f"b={b}"] = {"mean": float(np.mean(ratios)), "min": float(np.min(ratios)),
                         "max": float(np.max(ratios))}
    return {"measurement": "dissipation / hard-sphere loss", "contact_fraction": fraction,
            "dt_s": dt, **out}


def collision_rate(fraction: float, samples: int = 40) -> dict:
    hcs.CONTACT_FRACTION = fraction
    sim = hcs.build(10000, 0.1, 1.0)
    sim.run(time=3.0 / hcs.collision_frequency(0.1, hcs.T0))
    contacts, temps = [], []
    for _ in range(samples):
        sim.run(steps=25)
        diag = sim.diagnostics()
        contacts.append(diag["contacts"])
        temps.append(diag["granular_temperature"])
    t_c = lsd_collision_time(sim.contacts.particle_particle.k_n, sim.state.mass[0] / 2, 1.0)
    measured = 2.0 * np.mean(contacts) / (sim.state.n * t_c)
    enskog = hcs.collision_frequency(0.1, float(np.mean(temps)))
    return {"measurement": "collision rate / Enskog", "contact_fraction": fraction,
            "ratio": float(measured / enskog), "mean_contacts": float(np.mean(contacts))}


def deviation(fraction: float, n: int, phi: float, restitution: float) -> dict:
    hcs.CONTACT_FRACTION = fraction
    out = hcs.cool(n, phi, restitution)
    haff = analytic.haff_temperature(out["t"], hcs.T0, out["tau"])
    dev = out["T"] / haff - 1.0
    return {"measurement": "max |T/T_Haff - 1| up to 3 tau", "contact_fraction": fraction,
            "n": n, "phi": phi, "e": restitution, "max_deviation": float(np.abs(dev).max()),
            "deviation_every_0.3_tau": [round(float(x), 4) for x in dev[::3]],
            "steps": out["steps"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["dissipation", "collision-rate", "deviation"])
    ap.add_argument("--contact-fraction", type=float, default=hcs.CONTACT_FRACTION)
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--phi", type=float, default=0.1)
    ap.add_argument("--e", type=float, default=0.8)
    a = ap.parse_args(argv)
    if a.what == "dissipation":
        result = dissipation(a.contact_fraction)
    elif a.what == "collision-rate":
        result = collision_rate(a.contact_fraction)
    else:
        result = deviation(a.contact_fraction, a.n, a.phi, a.e)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
