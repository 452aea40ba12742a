"""Oblique impact of a sphere on a flat wall (VALIDATION.md section 2; MFiX test DEM05).

Alumina sphere d = 5 mm, rho = 4000 kg/m^3, |v| = 3.9 m/s, mu = 0.092, e = 1 (no damping),
LSD k_n = 1.72e7 N/m, k_t = 1.48e7 N/m (MFiX DEM05), no gravity, incidence theta from the
normal. Measured after the contact: tangential restitution v_t'/v_t of the centre, spin
|omega'| [rad/s] and rebound angle of the centre velocity [deg]. References:
- the MFiX DEM05 LSD particle-wall solution of MFiX's AUTOTEST files (same law and parameters),
  5-65 deg (the range it covers);
- the workplace's MFiX DEM05 LSD reference CSV and the rigid-body theory where the sphere slides
  throughout (theta >= 35 deg, above the critical angle 32.8 deg); below that angle the CSV holds
  the rigid-body rolling value, which tangential elasticity changes by design (see
  cases/data/oblique_impact_kharaz/README.md), so it is not used there.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.domain import Domain
from ..geometry.walls import PlaneWall
from ..materials import ContactModel, LinearSpringDashpot, Material
from ..simulation import Simulation
from . import analytic
from .metrics import CaseResult
from .schemes import apply_scheme
from .reference_data import oblique_mfix_lsd_particle_wall, oblique_mfix_lsd_reference

DIAMETER = 5.0e-3
DENSITY = 4000.0
SPEED = 3.9
FRICTION = 0.092
K_N = 1.72e7
K_T = 1.48e7


def impact(theta_deg: float, tcoll_ratio: float = 50.0, scheme: str = "euler",
           friction: float = FRICTION) -> dict:
    """One impact at theta_deg from the wall normal; returns vt_ratio, omega [rad/s], angle [deg]."""
    r = 0.5 * DIAMETER
    mat = Material("alumina", DENSITY)
    params = LinearSpringDashpot(k_n=K_N, restitution=1.0, friction=friction,
                                 k_t_ratio=K_T / K_N)
    sim = Simulation(Domain((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05)), [mat],
                     ContactModel(params, params),
                     walls=[PlaneWall((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                     tcoll_ratio=tcoll_ratio, threads=1, ordering=None)
    th = math.radians(theta_deg)
    vt, vn = SPEED * math.sin(th), SPEED * math.cos(th)
    sim.add_particles([[0.0, 0.0, r]], r, velocities=[[vt, 0.0, -vn]])
    apply_scheme(sim, scheme)
    started = False
    for _ in range(100000):
        sim.step()
        touching = sim.diagnostics()["wall_contacts"] > 0 or sim.state.x[0, 2] < r
        if touching:
            started = True
        elif started:
            break
    v = sim.state.v[0]
    w = sim.state.omega[0]
    return {"vt_ratio": v[0] / vt, "omega": float(np.linalg.norm(w)),
            "rebound_angle": math.degrees(math.atan2(v[0], v[2])), "vn_ratio": v[2] / vn}


def run(quick: bool = True, perturb: float = 0.0, scheme: str = "euler") -> CaseResult:
    """Validation case "oblique": theta = 5..85 deg (every 5 deg; quick: every 10 deg).

    Tolerances (absolute), from the spread between MFiX's own particle-particle and
    particle-wall columns and its step size (about 1.5 % in spin at 5 deg, where the spin is small
    and most sensitive to dt): against the MFiX AUTOTEST solution, v_t'/v_t within 0.015, spin
    within 5 % + 1 rad/s, rebound angle within 0.3 deg; in gross sliding (>= 35 deg) against the
    MFiX CSV and the rigid-body theory, v_t'/v_t within 0.005, spin within 1 %, angle within
    0.2 deg. ``perturb`` scales mu of the references by (1 + perturb) (the must-fail twin:
    +10 % on mu moves v_t'/v_t by 0.02 at 45 deg; below the critical angle it shifts the
    AUTOTEST curve by the change that mu makes to the rigid-body value).
    """
    res = CaseResult("oblique")
    angles = np.arange(5.0, 86.0, 10.0 if quick else 5.0)
    autotest = oblique_mfix_lsd_particle_wall()
    csv = oblique_mfix_lsd_reference()
    rows = []
    mu_ref = FRICTION * (1 + perturb)
    for th in angles:
        out = impact(float(th), scheme=scheme)
        rows.append((th, out["vt_ratio"], out["omega"], out["rebound_angle"]))
        rb = analytic.oblique_rigid_body(math.radians(th), mu_ref, 1.0)
        rb0 = analytic.oblique_rigid_body(math.radians(th), FRICTION, 1.0)
        shift_vt = float(rb["vt_ratio"] - rb0["vt_ratio"])
        shift_om = float(rb["omega_times_R_over_v"] - rb0["omega_times_R_over_v"]) \
            * SPEED / (0.5 * DIAMETER)
        if th <= autotest["impact_angle_deg"].max():
            a = autotest["impact_angle_deg"]
            ref_vt = float(np.interp(th, a, autotest["tangential_restitution"])) + shift_vt
            ref_om = float(np.interp(th, a, autotest["angular_velocity_rad_per_s"])) + shift_om
            ref_an = float(np.interp(th, a, autotest["rebound_angle_centre_deg"]))
            if perturb:
                ref_an = math.degrees(math.atan(ref_vt * math.tan(math.radians(th))))
            res.add(f"theta={th:g} vt_ratio vs MFiX autotest", out["vt_ratio"], ref_vt, 0.015)
            res.add(f"theta={th:g} omega vs MFiX autotest", out["omega"], ref_om,
                    0.05 * ref_om + 1.0, "rad/s")
            res.add(f"theta={th:g} rebound angle vs MFiX autotest", out["rebound_angle"],
                    ref_an, 0.3, "deg")
        if th >= 35.0 and th <= csv["impact_angle_deg"].max():
            a = csv["impact_angle_deg"]
            ref_vt = float(np.interp(th, a, csv["tangential_restitution"])) + shift_vt
            res.add(f"theta={th:g} vt_ratio vs MFiX CSV", out["vt_ratio"], ref_vt, 0.005)
        if th >= 35.0:
            om = float(rb["omega_times_R_over_v"]) * SPEED / (0.5 * DIAMETER)
            res.add(f"theta={th:g} vt_ratio vs rigid body", out["vt_ratio"],
                    float(rb["vt_ratio"]), 0.005)
            res.add(f"theta={th:g} omega vs rigid body", out["omega"], om, 0.01 * om, "rad/s")
            res.add(f"theta={th:g} rebound angle vs rigid body", out["rebound_angle"],
                    math.degrees(float(rb["rebound_angle_rad"])), 0.2, "deg")
    res.curves["measured"] = rows
    return res
