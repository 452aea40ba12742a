"""Elastic Hertz head-on impact (VALIDATION.md section 3): peak force, maximum overlap and
contact time against the closed forms, particle-particle and particle-wall.

Alumina spheres d = 5 mm (rho = 4000 kg/m^3, E = 380 GPa, nu = 0.23) at relative speed
3.9 m/s; wall of soda-lime glass (E = 70 GPa, nu = 0.25), as in Kharaz et al. (2001).
"""

from __future__ import annotations

import numpy as np

from ..geometry.domain import Domain
from ..geometry.walls import PlaneWall
from ..materials import ContactModel, HertzMindlin, Material
from ..simulation import Simulation
from . import analytic
from .metrics import CaseResult
from .schemes import apply_scheme

DIAMETER = 5.0e-3
SPEED = 3.9
ALUMINA = Material("alumina", 4000.0, 380e9, 0.23)
GLASS = Material("glass", 2500.0, 70e9, 0.25)


def collide(wall: bool, tcoll_ratio: float = 50.0, scheme: str = "euler") -> dict:
    r = 0.5 * DIAMETER
    params = HertzMindlin(restitution=1.0)
    contacts = ContactModel(params, params, wall_materials=[GLASS])
    walls = [PlaneWall((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), material="glass")] if wall else []
    sim = Simulation(Domain((-0.05,) * 3, (0.05,) * 3), [ALUMINA], contacts, walls=walls,
                     tcoll_ratio=tcoll_ratio, threads=1, impact_speed=SPEED, ordering=None)
    apply_scheme(sim, scheme)
    if wall:
        sim.add_particles([[-r, 0, 0]], r, velocities=[[SPEED, 0, 0]])
        e_star = analytic.hertz_effective_modulus(380e9, 0.23, 70e9, 0.25)
        m_eff, r_eff = sim.state.mass[0], r
    else:
        sim.add_particles([[-r, 0, 0], [r, 0, 0]], r,
                          velocities=[[0.5 * SPEED, 0, 0], [-0.5 * SPEED, 0, 0]])
        e_star = analytic.hertz_effective_modulus(380e9, 0.23, 380e9, 0.23)
        m_eff, r_eff = 0.5 * sim.state.mass[0], 0.5 * r

    def overlap():
        x = sim.state.x
        return r + x[0, 0] if wall else 2 * r - (x[1, 0] - x[0, 0])

    peak_force = 0.0
    max_overlap = 0.0
    previous = (0.0, 0.0)
    contact_time = np.nan
    for _ in range(100000):
        sim.step()
        peak_force = max(peak_force, abs(float(sim.state.force[0, 0])))
        delta = overlap()
        max_overlap = max(max_overlap, delta)
        if delta < 0.0:
            t0, d0 = previous
            contact_time = t0 + (sim.time - t0) * d0 / (d0 - delta)
            break
        previous = (sim.time, delta)
    return {
        "peak_force": peak_force, "max_overlap": max_overlap, "contact_time": contact_time,
        "peak_force_exact": float(analytic.hertz_peak_force(m_eff, SPEED, e_star, r_eff)),
        "max_overlap_exact": float(analytic.hertz_max_overlap(m_eff, SPEED, e_star, r_eff)),
        "contact_time_exact": float(analytic.hertz_contact_time(m_eff, SPEED, e_star, r_eff)),
    }


def run(quick: bool = True, perturb: float = 0.0, scheme: str = "euler") -> CaseResult:
    """Validation case "hertz": each quantity within 1 % of the closed form at tcoll_ratio 50
    (the issue's tolerance). ``perturb`` scales E* in the references by (1 + perturb)
    (must-fail twin: a 5 % wrong E* moves t_c by 2 % and the peak force by 2 %)."""
    res = CaseResult("hertz")
    for wall in (False, True):
        out = collide(wall, scheme=scheme)
        kind = "pw" if wall else "pp"
        s = 1 + perturb
        ref_f = out["peak_force_exact"] * s ** 0.4      # F_max ~ E*^(2/5)
        ref_d = out["max_overlap_exact"] * s ** -0.4    # delta_max ~ E*^(-2/5)
        ref_t = out["contact_time_exact"] * s ** -0.4   # t_c ~ E*^(-2/5)
        res.add(f"{kind} peak force", out["peak_force"], ref_f, 0.01 * ref_f, "N")
        res.add(f"{kind} max overlap", out["max_overlap"], ref_d, 0.01 * ref_d, "m")
        res.add(f"{kind} contact time", out["contact_time"], ref_t, 0.01 * ref_t, "s")
    return res
