"""Binary normal collision with the linear spring-dashpot law (VALIDATION.md section 1).

Two equal spheres (or one sphere and a plane wall) touch at t = 0 with normal approach speed
v0; the run ends when the contact has opened. Measured: restitution e' = |v_rel after| /
|v_rel before| and contact duration (the time at which the overlap, interpolated linearly
between the last two steps, returns to zero), against the exact solution e = exp(-gamma t_c),
t_c = pi / omega_d. The MFiX model is
implemented (tensile damping force not clipped), so the exact reference is the unclipped one.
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

DIAMETER = 1.0e-3   # [m]
DENSITY = 2500.0    # [kg/m^3]
K_N = 1.0e4         # [N/m]
SPEED = 1.0         # [m/s] normal approach speed (relative, for particle-particle)
RESTITUTIONS = (0.5, 0.8, 0.95, 1.0)
TCOLL_RATIOS = (10, 20, 50, 100, 200)


def collide(restitution: float, tcoll_ratio: float, wall: bool, scheme: str = "euler",
            **scheme_options) -> dict:
    """Run one head-on collision; returns measured and exact restitution and contact time [s]."""
    r = 0.5 * DIAMETER
    mat = Material("glass", DENSITY)
    params = LinearSpringDashpot(k_n=K_N, restitution=restitution)
    contacts = ContactModel(params, params)
    dom = Domain((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01))
    walls = [PlaneWall((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0))] if wall else []
    sim = Simulation(dom, [mat], contacts, walls=walls, tcoll_ratio=tcoll_ratio, threads=1,
                     ordering=None)
    if wall:
        sim.add_particles([[-r, 0, 0]], r, velocities=[[SPEED, 0, 0]])
        m_eff = sim.state.mass[0]
    else:
        sim.add_particles([[-r, 0, 0], [r, 0, 0]], r,
                          velocities=[[0.5 * SPEED, 0, 0], [-0.5 * SPEED, 0, 0]])
        m_eff = 0.5 * sim.state.mass[0]
    integrator = _integrator(scheme, sim, scheme_options)

    def overlap():
        x = sim.state.x
        return r + x[0, 0] if wall else 2 * r - (x[1, 0] - x[0, 0])

    in_contact_time = math.nan
    previous = (0.0, 0.0)
    for _ in range(1000000):
        integrator(sim)
        delta = overlap()
        if delta < 0.0:
            t0, d0 = previous
            in_contact_time = t0 + (sim.time - t0) * d0 / (d0 - delta)
            break
        previous = (sim.time, delta)
    v_after = (sim.state.v[0, 0] if wall else sim.state.v[0, 0] - sim.state.v[1, 0])
    eta_n = analytic.lsd_damping_from_restitution(K_N, m_eff, restitution)
    return {
        "restitution": abs(v_after) / SPEED,
        "restitution_exact": float(analytic.lsd_restitution(K_N, m_eff, eta_n)),
        "contact_time": in_contact_time,
        "contact_time_exact": float(analytic.lsd_collision_time(K_N, m_eff, eta_n)),
        "dt": sim.dt,
    }


def discrete_restitution(k_n: float, restitution: float, radius: float, density: float,
                         dt: float, speed: float = 1.0) -> float:
    """Restitution that the time-discrete scheme actually produces for a head-on pp collision of
    two equal spheres with LSD (k_n [N/m], e, radius [m], density [kg/m^3]) at a fixed dt [s]
    (touching at t = 0, approach speed [m/s]). Differs from e by the scheme's O(dt) error."""
    params = LinearSpringDashpot(k_n=k_n, restitution=restitution)
    sim = Simulation(Domain((-1.0,) * 3, (1.0,) * 3), [Material("m", density)],
                     ContactModel(params), dt=dt, threads=1, ordering=None)
    sim.add_particles([[-radius, 0, 0], [radius, 0, 0]], radius,
                      velocities=[[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
    for _ in range(1000000):
        sim.step()
        if sim.state.x[1, 0] - sim.state.x[0, 0] > 2 * radius:
            break
    return float(sim.state.v[1, 0] - sim.state.v[0, 0]) / speed


def _integrator(scheme: str, sim: Simulation, options: dict):
    apply_scheme(sim, scheme)

    def step(s):
        s.step()
    return step


def convergence_order(ratios, errors) -> float:
    """Least-squares slope of log(error) against log(dt) (dt ~ 1/tcoll_ratio)."""
    x = -np.log(np.asarray(ratios, float))
    y = np.log(np.maximum(np.asarray(errors, float), 1e-300))
    return float(np.polyfit(x, y, 1)[0])


def run(quick: bool = True, perturb: float = 0.0, scheme: str = "euler") -> CaseResult:
    """Validation case "binary", pp and pw, e in {0.5, 0.8, 0.95, 1.0}, tcoll_ratio 10..200.

    Checks, with tolerances from the scheme's measured first-order error (e error ~ 0.7 e /
    tcoll_ratio for pp at e = 0.5, the worst case; tests/validation/test_binary_lsd.py):
    - at tcoll_ratio 200: |e' - e| <= 0.005 e and |t_c' - t_c| <= 0.005 t_c;
    - pp, e < 1: the Richardson extrapolation 2 e'(200) - e'(100) of a first-order scheme is
      within 0.001 e of the exact e (convergence to the exact solution, not just closeness);
    - pp, e < 1: the measured order of the e error over tcoll_ratio 10..200 is 1 +- 0.2.
    The errors at tcoll_ratio 50 (the MFiX default) are reported in ``curves["table"]``.
    ``perturb`` scales the reference e by (1 + perturb): the must-fail twin.
    """
    res = CaseResult("binary")
    if scheme not in ("euler", "euler-free", "multirate"):
        # a fixed-step scheme runs the convergence checks; euler-free and multirate are
        # symplectic Euler inside the contact, and these collisions start in contact
        return _run_other_scheme(res, perturb, scheme)
    table = []
    conv = {}
    ratios = TCOLL_RATIOS
    for wall in (False, True):
        kind = "pw" if wall else "pp"
        for e in RESTITUTIONS:
            runs = {ratio: collide(e, ratio, wall, scheme) for ratio in ratios}
            for ratio, out in runs.items():
                table.append((kind, e, ratio, out["restitution"], out["restitution_exact"],
                              out["contact_time"], out["contact_time_exact"]))
            fine = runs[200]
            e_ref = fine["restitution_exact"] * (1 + perturb)
            res.add(f"{kind} e={e} restitution (tcoll_ratio 200)", fine["restitution"], e_ref,
                    0.005 * e)
            res.add(f"{kind} e={e} contact_time (tcoll_ratio 200)", fine["contact_time"],
                    fine["contact_time_exact"], 0.005 * fine["contact_time_exact"], "s")
            errs_e = [abs(runs[q]["restitution"] - runs[q]["restitution_exact"]) for q in ratios]
            errs_t = [abs(runs[q]["contact_time"] - runs[q]["contact_time_exact"])
                      for q in ratios]
            order = convergence_order(ratios, errs_e)
            conv[f"{kind} e={e}"] = {"ratios": list(ratios), "restitution_error": errs_e,
                                     "contact_time_error": errs_t, "order": order}
            if kind == "pp" and e < 1.0:
                extrapolated = 2 * runs[200]["restitution"] - runs[100]["restitution"]
                res.add(f"pp e={e} restitution, Richardson-extrapolated", extrapolated, e_ref,
                        0.001 * e)
                res.add(f"pp e={e} order of the restitution error", order, 1.0, 0.2)
    res.curves["convergence"] = conv
    res.curves["table"] = table
    res.info["order_note"] = ("symplectic Euler: first order in dt for e < 1; "
                              "third order for e = 1 (pp, integer tcoll_ratio)")
    return res


def _run_other_scheme(res: CaseResult, perturb: float, scheme: str) -> CaseResult:
    """The binary case for a scheme that chooses its own dt (adaptive): e and t_c of every
    collision, pp and pw, within the same tolerances as the fixed scheme at tcoll_ratio 200
    (0.005 e and 0.005 t_c); the convergence checks over tcoll_ratio do not apply."""
    table = []
    for wall in (False, True):
        kind = "pw" if wall else "pp"
        for e in RESTITUTIONS:
            out = collide(e, 50, wall, scheme)
            table.append((kind, e, scheme, out["restitution"], out["restitution_exact"],
                          out["contact_time"], out["contact_time_exact"]))
            e_ref = out["restitution_exact"] * (1 + perturb)
            res.add(f"{kind} e={e} restitution ({scheme})", out["restitution"], e_ref, 0.005 * e)
            res.add(f"{kind} e={e} contact_time ({scheme})", out["contact_time"],
                    out["contact_time_exact"], 0.005 * out["contact_time_exact"], "s")
    res.curves["table"] = table
    res.info["scheme"] = scheme
    return res
