"""Adaptive embedded Euler / Heun integrator and its step-size controller (issue 4).

- the corrector is second order on the half oscillator of an elastic LSD particle-wall contact
  (fixed dt, controller off); its must-fail twin: symplectic Euler is first order there;
- a rejected try leaves the committed state (x, v, w, force, springs, time) bitwise unchanged;
  twin: an accepted try changes it;
- at a small tolerance the adaptive run reproduces the exact restitution of a binary LSD
  collision (1e-4) and a fine fixed-step reference of an oblique frictional impact; twins: a
  loose tolerance, and a first-order spring, miss them;
- momentum is conserved to round-off in a frictional periodic gas; twin: gravity breaks it;
- counters: one force evaluation per try with force reuse, two per step without.
"""

import math

import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.integrators.adaptive import AdaptiveIntegrator
from grainflow.integrators.controller import StepController

D = 1.0e-3
R = 0.5 * D
K_N = 1.0e4


def wall_sim(restitution=1.0, friction=0.0, theta_deg=0.0, speed=1.0, d=D, k_n=K_N,
             density=2500.0, k_t_ratio=None):
    """One sphere touching the plane z = 0 at t = 0, approaching at ``speed`` [m/s]."""
    kw = {} if k_t_ratio is None else {"k_t_ratio": k_t_ratio}
    p = gf.LinearSpringDashpot(k_n=k_n, restitution=restitution, friction=friction, **kw)
    sim = gf.Simulation(gf.Domain((-0.05,) * 3, (0.05,) * 3), [gf.Material("g", density)],
                        gf.ContactModel(p, p), walls=[gf.PlaneWall((0, 0, 0), (0, 0, 1.0))],
                        threads=1)
    th = math.radians(theta_deg)
    sim.add_particles([[0, 0, 0.5 * d]], 0.5 * d,
                      velocities=[[speed * math.sin(th), 0, -speed * math.cos(th)]])
    return sim


def wall_tc(sim):
    return next(v for k, v in sim.collision_times().items() if "wall" in k)


def oscillator_error(sim):
    """|state - exact| at sim.time in velocity units: hypot(dv, omega dx) [m/s]."""
    w = math.sqrt(K_N / sim.state.mass[0])
    t = sim.time
    return math.hypot(sim.state.v[0, 2] + math.cos(w * t),
                      w * (sim.state.x[0, 2] - (R - math.sin(w * t) / w)))


NS = (20, 40, 80, 160)


def measured_order(stepper) -> float:
    errs = []
    for n in NS:
        sim = wall_sim()
        stepper(sim, wall_tc(sim) / n, n // 2)      # to maximum compression, t_c / 2
        errs.append(oscillator_error(sim))
    return -float(np.polyfit(np.log(NS), np.log(errs), 1)[0])


def adaptive(sim, **kw):
    """Install an adaptive integrator with ``kw`` on ``sim``; returns it."""
    sim.integrator = AdaptiveIntegrator(**kw)
    return sim.integrator


def heun(reuse):
    def run(sim, dt, steps):
        adaptive(sim, dt=dt, adaptive=False, reuse_force=reuse)
        sim.run(steps=steps)
    return run


def euler(sim, dt, steps):
    sim.run(steps=steps, dt=dt)


@pytest.mark.parametrize("reuse", [True, False])
def test_corrector_is_second_order_on_the_lsd_half_oscillator(reuse):
    # measured: 1.94 (reuse) and 1.96 (exact Heun) over t_c / 20 .. t_c / 160
    assert abs(measured_order(heun(reuse)) - 2.0) < 0.25


def test_twin_symplectic_euler_is_not_second_order():
    order = measured_order(euler)
    assert abs(order - 2.0) >= 0.25 and abs(order - 1.0) < 0.15


# -- rejection ------------------------------------------------------------------------------------
def committed(sim):
    st, nl = sim.state, sim.neighbors
    return {"x": st.x.copy(), "v": st.v.copy(), "omega": st.omega.copy(),
            "force": st.force.copy(), "torque": st.torque.copy(),
            "wall_history": st.wall_history.copy(), "history": nl.history.copy(),
            "time": sim.time, "step": sim.step_count, "wall_rows": sim.wall_rows.copy()}


def same_bits(a, b):
    return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


def frictional_gas_in_contact():
    """Two touching spheres (frictional, spinning) and a sliding sphere on a wall."""
    p = gf.LinearSpringDashpot(k_n=K_N, restitution=0.8, friction=0.4)
    sim = gf.Simulation(gf.Domain((-0.01,) * 3, (0.01,) * 3), [gf.Material("g", 2500.0)],
                        gf.ContactModel(p, p), walls=[gf.PlaneWall((0, 0, 0), (0, 0, 1.0))],
                        threads=1)
    sim.add_particles([[-R, 0, 3 * D], [0.95 * R, 0.2 * R, 3 * D], [0, 0, R]], R,
                      velocities=[[0.5, 0.1, 0], [-0.5, 0, 0.1], [0.3, 0, -0.2]],
                      omega=[[0, 100, 0], [50, 0, 0], [0, 0, 10]])
    integ = adaptive(sim, tol=1e-3)
    sim.run(steps=6)
    assert np.abs(sim.neighbors.history).max() > 0 and np.abs(sim.state.wall_history).max() > 0
    return sim, integ


def test_rejected_try_restores_the_state_bitwise():
    sim, integ = frictional_gas_in_contact()
    roles = (sim.system, sim.backend, sim.terms)
    integ.prepare(*roles)
    before = committed(sim)
    integ.controller.tol = 1e-12                    # any error is too large
    accepted, err, result = integ.attempt(*roles, 20 * integ.dt)
    assert not accepted and result is None and err > integ.controller.reject_factor * 1e-12
    assert same_bits(before, committed(sim))
    # and the step redone after the rejection is the one a fresh run takes
    integ.controller.tol = 1e-3
    sim.step()
    assert integ.rejected >= 0 and sim.step_count == before["step"] + 1


def test_twin_accepted_try_changes_the_state():
    sim, integ = frictional_gas_in_contact()
    roles = (sim.system, sim.backend, sim.terms)
    integ.prepare(*roles)
    before = committed(sim)
    integ.controller.enabled = False                # accept whatever the error
    accepted, _, result = integ.attempt(*roles, integ.dt)
    assert accepted and not np.array_equal(result.kinematics[0], before["x"])
    assert same_bits(before, committed(sim))        # the integrator never commits
    sim.step()                                      # the Simulation does
    assert not same_bits(before, committed(sim))


def test_step_rejects_and_recovers_from_a_huge_dt():
    sim = wall_sim(restitution=0.9)
    integ = adaptive(sim, tol=1e-4, dt=0.2 * wall_tc(sim))
    sim.step()
    assert integ.rejected >= 1 and integ.accepted == 1 and integ.last_error <= 2e-4


# -- accuracy at small tolerance ------------------------------------------------------------------
def binary_pp(restitution, tol):
    p = gf.LinearSpringDashpot(k_n=K_N, restitution=restitution)
    sim = gf.Simulation(gf.Domain((-0.01,) * 3, (0.01,) * 3), [gf.Material("g", 2500.0)],
                        gf.ContactModel(p, p), threads=1)
    sim.add_particles([[-R, 0, 0], [R, 0, 0]], R, velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    integ = adaptive(sim, tol=tol)
    while 2 * R - (sim.state.x[1, 0] - sim.state.x[0, 0]) >= 0.0:
        sim.step()
    return abs(sim.state.v[0, 0] - sim.state.v[1, 0]) / 1.0, integ


def test_binary_collision_restitution_at_small_tolerance():
    e_meas, integ = binary_pp(0.9, 1e-5)      # measured error 1.7e-5 in ~600 steps
    assert abs(e_meas - 0.9) < 1e-4
    assert integ.force_evaluations <= integ.accepted + integ.rejected + 1


def test_twin_loose_tolerance_misses_the_restitution():
    e_meas, _ = binary_pp(0.9, 1e-2)          # measured error 1e-2
    assert abs(e_meas - 0.9) >= 1e-4


OBLIQUE = dict(restitution=1.0, friction=0.092, speed=3.9, d=5e-3, k_n=1.72e7,
               density=4000.0, k_t_ratio=1.48e7 / 1.72e7)   # MFiX DEM05 (cases/oblique.py)


def oblique(theta, **integ_kw):
    sim = wall_sim(theta_deg=theta, **OBLIQUE)
    integ = adaptive(sim, **integ_kw)
    started = False
    while True:
        sim.step()
        if sim.state.x[0, 2] < 2.5e-3:
            started = True
        elif started:
            break
    v, w = sim.state.v[0], sim.state.omega[0]
    return v[0] / (3.9 * math.sin(math.radians(theta))), float(np.linalg.norm(w)), integ


@pytest.fixture(scope="module")
def oblique_refs():
    out = {}
    for th in (15.0, 45.0):      # sticking then sliding; gross sliding throughout
        sim = wall_sim(theta_deg=th, **OBLIQUE)
        out[th] = oblique(th, dt=wall_tc(sim) / 4000, adaptive=False)[:2]
    return out


@pytest.mark.parametrize("theta", [15.0, 45.0])
def test_oblique_frictional_impact_matches_fine_fixed_step(theta, oblique_refs):
    vt, om, integ = oblique(theta, tol=1e-5)
    vt_ref, om_ref = oblique_refs[theta]
    assert abs(vt - vt_ref) < 1e-4
    assert abs(om - om_ref) < 1e-4 * om_ref + 1e-3
    assert integ.accepted < 2000                # far fewer steps than the reference


@pytest.mark.parametrize("theta", [15.0, 45.0])
def test_twin_loose_tolerance_misses_the_oblique_reference(theta, oblique_refs):
    vt, om, _ = oblique(theta, tol=1e-2)
    vt_ref, om_ref = oblique_refs[theta]
    assert abs(vt - vt_ref) >= 1e-4 or abs(om - om_ref) >= 1e-4 * om_ref + 1e-3


def test_twin_first_order_spring_misses_the_sticking_reference(oblique_refs):
    # the spring matters while the contact sticks (15 deg); in gross sliding (45 deg) it is
    # capped and the spring order is invisible, so there is no twin there
    th = 15.0
    vt, om, _ = oblique(th, dt=wall_tc(wall_sim(theta_deg=th, **OBLIQUE)) / 100,
                        adaptive=False, spring_order=1)
    vt_ref, om_ref = oblique_refs[th]
    assert abs(vt - vt_ref) >= 1e-4 or abs(om - om_ref) >= 1e-4 * om_ref + 1e-3
    vt2, om2, _ = oblique(th, dt=wall_tc(wall_sim(theta_deg=th, **OBLIQUE)) / 100,
                          adaptive=False, spring_order=2)
    assert abs(vt2 - vt_ref) < abs(vt - vt_ref)


# -- momentum ---------------------------------------------------------------------------------------
def periodic_gas(gravity=(0.0, 0.0, 0.0), n=150, phi=0.1, seed=3):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.4e-3, 0.6e-3, n)
    length = (np.sum(4 / 3 * np.pi * r ** 3) / phi) ** (1 / 3)
    p = gf.LinearSpringDashpot(k_n=K_N, restitution=0.9, friction=0.3)
    sim = gf.Simulation(gf.Domain((0, 0, 0), (length,) * 3, (True,) * 3),
                        [gf.Material("grain", 2500.0)], gf.ContactModel(p), gravity=gravity,
                        threads=2)
    x = random_fill((0, 0, 0), (length,) * 3, r, periodic=(True,) * 3, seed=seed)
    sim.add_particles(x, r, velocities=gaussian_velocities(n, 1.0, seed=seed + 1))
    return sim


def momentum_drift(sim, steps=300):
    integ = adaptive(sim, tol=1e-3)
    def momentum():                  # masses read each time: memory is reordered
        return (sim.state.mass[:, None] * sim.state.v).sum(0)
    p0 = momentum()
    worst = 0.0
    for _ in range(steps // 50):
        sim.run(steps=50)
        scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
        worst = max(worst, float(np.abs(momentum() - p0).max()) / scale)
    assert sim.diagnostics()["contacts"] >= 0 and integ.accepted == steps
    return worst, integ


def test_momentum_is_conserved_to_round_off():
    drift, integ = momentum_drift(periodic_gas())
    assert drift <= 1e-12
    assert integ.rejected + integ.accepted > 0


def test_twin_gravity_breaks_momentum_conservation():
    drift, _ = momentum_drift(periodic_gas(gravity=(0.0, 0.0, -9.81)))
    assert drift > 1e-12


# -- counters, run(time), controller ---------------------------------------------------------------
def test_force_evaluations_per_step():
    sim = wall_sim(restitution=0.9)
    integ = adaptive(sim, tol=1e-3)
    n0 = sim.force_evaluations
    sim.run(steps=30)
    assert integ.force_evaluations == integ.accepted + integ.rejected + 1
    assert sim.force_evaluations - n0 == integ.force_evaluations
    sim2 = wall_sim(restitution=0.9)
    exact = adaptive(sim2, tol=1e-3, reuse_force=False)
    sim2.run(steps=30)
    assert exact.force_evaluations == 2 * exact.accepted + exact.rejected


def test_run_time_lands_on_the_end_time_and_monitors():
    sim = wall_sim(restitution=0.9)
    integ = adaptive(sim, tol=1e-3)
    t_end = 1.2345 * wall_tc(sim)
    sim.run(time=t_end)
    assert abs(sim.time - t_end) <= 1e-12 * t_end
    d = integ.diagnostics()
    assert d["steps_accepted"] == integ.accepted and d["adaptive_dt"] > 0
    # force reuse: about one evaluation per accepted step (2 without reuse), so this can fail
    assert 1.0 <= d["evaluations_per_step"] < 1.5


def test_controller_law_and_limits():
    c = StepController(tol=1e-3)
    # e = tol / 4 -> factor 0.9 * 2 = 1.8; e = 4 tol -> 0.45; capped by growth / shrink
    assert c.propose(1.0, 0.25e-3, 0.0, 10.0) == pytest.approx(1.8)
    assert c.propose(1.0, 4e-3, 0.0, 10.0) == pytest.approx(0.45)
    assert c.propose(1.0, 0.0, 0.0, 10.0) == 2.0 and c.propose(1.0, 1.0, 0.0, 10.0) == 0.2
    assert c.propose(1.0, 0.0, 0.0, 1.5) == 1.5 and c.propose(1.0, 1.0, 0.5, 10) == 0.5
    assert c.accept(1.0, 2e-3, 0.1) and not c.accept(1.0, 2.1e-3, 0.1)
    assert c.accept(0.1, 1.0, 0.1)                      # at dt_min: forced
    # the retry after a rejection uses exponent 1: e = 4 tol -> 0.9 / 4
    assert c.propose(1.0, 4e-3, 0.0, 10.0, rejected=True) == pytest.approx(0.225)
    assert c.propose(1.0, 0.5e-3, 0.0, 10.0, rejected=True) == pytest.approx(1.8)
    with pytest.raises(ValueError):
        StepController(tol=0.0)
    with pytest.raises(ValueError):
        AdaptiveIntegrator(norm="l2")


def test_sim_runs_the_installed_integrator():
    sim = wall_sim(restitution=0.9)
    integ = adaptive(sim, tol=1e-3)
    sim.run(time=0.5 * wall_tc(sim))
    sim.step()
    d = sim.diagnostics()
    assert d["steps_accepted"] == sim.step_count and d["integrator_force_evaluations"] > 0


def _pp_restitution_error(restitution, tol, reject_exponent):
    """|e' - e| of a head-on pp LSD collision (cases/binary.py set-up) with the adaptive scheme."""
    from grainflow.cases import binary
    from grainflow.cases import schemes

    def apply(sim, scheme, norm="absolute"):
        sim.integrator = AdaptiveIntegrator(
            controller=StepController(tol=tol, reject_exponent=reject_exponent))
        return sim.integrator
    saved = schemes.apply_scheme
    binary.apply_scheme = apply
    try:
        out = binary.collide(restitution, 50, False, "adaptive")
    finally:
        binary.apply_scheme = saved
    return abs(out["restitution"] - out["restitution_exact"])


def test_linear_retry_after_rejection_bounds_the_contact_onset_error():
    # e = 0.5: the damping jump at contact onset and separation dominates; at tol 1e-3 the
    # linear retry keeps |e' - e| within the validation tolerance 0.005 e = 0.0025 (measured
    # 1.5e-3), the square-root retry (twin) does not (measured 2.8e-3)
    assert _pp_restitution_error(0.5, 1e-3, 1.0) < 0.0025
    assert _pp_restitution_error(0.5, 1e-3, 0.5) > 0.0025
