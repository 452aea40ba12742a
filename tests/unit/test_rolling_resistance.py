"""Constant-torque rolling resistance (physics/rolling.py: model A of Ai et al. 2011 with the
one-step limiter) against closed forms, through the public API and at the body level.

Wall. A solid sphere (I = 2/5 m R^2) rolling without slip on a plane under gravity, with
rolling torque M = mu_r R |F_n| = mu_r R m g. The tangential force F acts at the contact point,
so about that point only M acts:  m R dv/dt + I dw/dt = -M  (v the centre speed, w the spin).
The symplectic Euler step keeps this exactly (m R dv + I dw = -M dt every step), and with
v = w R:  a = M / (m R + I / R) = (5/7) mu_r g,  t_stop = v0 / a.

Pair. Two equal spheres stacked on a frictionless wall, the upper one (mass m) resting on the
lower, spinning in opposite senses about a horizontal axis (w_upper = -w_lower, like meshing
gears): their surfaces move together at the contact, so the tangential force stays zero and
only the rolling torque acts, with |F_n| = m g and R* = R/2. The relative spin decays at
|dw_rel/dt| = mu_r R* m g / I_eff with I_eff = I I / (I + I) = I/2, i.e. 2.5 mu_r g / R.

After the stop, model A without the limiter flips the torque every step and the spin with it
(amplitude M dt / I_eff); the limiter (|M| <= |w_rel| I_eff / dt) stops the relative spin in
one step. Every check has a must-fail twin: the perturbed prediction lies outside the
tolerance. Tolerances are absolute unless stated.
"""

import math

import numpy as np
import pytest

from grainflow.geometry.domain import Domain
from grainflow.geometry.walls import PlaneWall
from grainflow.kernels.pair_body import particle_pair, wall_contact
from grainflow.materials import ContactModel, LinearSpringDashpot, Material
from grainflow.physics.rolling import rolling_torque
from grainflow.simulation import Simulation

R = 5.0e-3              # [m]
RHO = 2500.0            # [kg/m^3]
G = 9.81                # [m/s^2]
MU_R = 0.1              # rolling friction [-]
MU = 0.5                # sliding friction [-]: > (2/7) mu_r, so the sphere never slips
K_N = 1.0e4             # [N/m]
E = 0.5                 # restitution [-]
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3
INERTIA = 0.4 * MASS * R ** 2
V0 = 0.1                # [m/s]
W0 = 20.0               # [rad/s], pair case: each sphere, opposite senses

A_WALL = 5.0 / 7.0 * MU_R * G                       # [m/s^2]
T_STOP_WALL = V0 / A_WALL                           # [s]
RATE_PAIR = MU_R * (0.5 * R) * MASS * G / (0.5 * INERTIA)   # [rad/s^2] = 2.5 mu_r g / R
T_STOP_PAIR = 2.0 * W0 / RATE_PAIR                  # [s]


def _box():
    return Domain((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05))


def _sim(pp, pw):
    return Simulation(_box(), [Material("glass", RHO)], ContactModel(pp, pw),
                      gravity=(0.0, 0.0, -G), walls=[PlaneWall((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                      threads=1)


def _flip_fraction(w):
    """Fraction of consecutive steps at which w changes sign (1: flips every step)."""
    s = np.sign(w)
    return float(np.mean(s[1:] * s[:-1] < 0.0))


# ---------------------------------------------------------------------------------------------
# a sphere rolling on a plane wall
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rolling_on_wall():
    law = LinearSpringDashpot(k_n=K_N, restitution=E, friction=MU, rolling_friction=MU_R)
    sim = _sim(law, law)
    # resting on the wall at the static overlap m g / k_n, so |F_n| = m g from the start
    sim.add_particles([[0.0, 0.0, R - MASS * G / K_N]], R, velocities=[[V0, 0.0, 0.0]],
                      omega=[[0.0, V0 / R, 0.0]])
    dt = sim.dt
    steps = int((T_STOP_WALL + 0.05) / dt)
    t, v, w = np.empty(steps), np.empty(steps), np.empty(steps)
    for k in range(steps):
        sim.step(dt)
        t[k], v[k], w[k] = sim.time, sim.state.v[0, 0], sim.state.omega[0, 1]
    return {"dt": dt, "t": t, "v": v, "w": w}


def _wall_rates(run):
    t, v, w = run["t"], run["v"], run["w"]
    # after the start-up transient of the tangential spring (decayed within ~10 ms)
    sel = (t > 0.25 * T_STOP_WALL) & (t < 0.75 * T_STOP_WALL)
    a_v = -np.polyfit(t[sel], v[sel], 1)[0]
    a_w = -np.polyfit(t[sel], w[sel] * R, 1)[0]
    # angular momentum about the contact point, m R v + I w: decays at exactly M in the scheme
    sel_all = t < 0.9 * T_STOP_WALL
    torque = -np.polyfit(t[sel_all], MASS * R * v[sel_all] + INERTIA * w[sel_all], 1)[0]
    slip = float(np.max(np.abs(v[sel] - w[sel] * R)))
    return a_v, a_w, torque, slip


# relative tolerance on the deceleration: m R v + I w is exact to round-off (the spring force
# passes through the contact point), and v = w R once the start-up oscillation of the
# tangential spring (4e-4 m/s, period ~2 ms, damped by eta_t) has decayed; 1e-4 leaves a
# margin of 100 to a 1 % error in mu_r.
TOL_A = 1.0e-4
TOL_TORQUE = 1.0e-8     # relative, round-off over ~1e4 steps


def test_rolling_sphere_decelerates_at_five_sevenths_mu_r_g(rolling_on_wall):
    a_v, a_w, torque, slip = _wall_rates(rolling_on_wall)
    assert abs(a_v - A_WALL) < TOL_A * A_WALL
    assert abs(a_w - A_WALL) < TOL_A * A_WALL
    assert abs(torque - MU_R * R * MASS * G) < TOL_TORQUE * MU_R * R * MASS * G
    assert slip < 1.0e-6 * V0                       # rolling without slip throughout


def test_rolling_sphere_deceleration_twin(rolling_on_wall):
    a_v, a_w, torque, _ = _wall_rates(rolling_on_wall)
    wrong_mu = 5.0 / 7.0 * (1.01 * MU_R) * G         # mu_r off by 1 %
    sliding_block = MU_R * G                         # the rotational inertia forgotten
    for a_ref in (wrong_mu, sliding_block):
        assert abs(a_v - a_ref) > TOL_A * a_ref
        assert abs(a_w - a_ref) > TOL_A * a_ref
    m_ref = 1.01 * MU_R * R * MASS * G
    assert abs(torque - m_ref) > TOL_TORQUE * m_ref


def _wall_stop_time(run):
    k = int(np.argmax(run["v"] <= 0.0))
    assert run["v"][k] <= 0.0, "the sphere did not stop"
    return run["t"][k]


def test_rolling_sphere_stops_at_v0_over_a(rolling_on_wall):
    # tolerance 2 dt: the zero crossing is seen at the next step (<= 1 dt); the start-up
    # transient leaves no offset on the line (it conserves m R v + I w), one dt of margin
    dt = rolling_on_wall["dt"]
    assert abs(_wall_stop_time(rolling_on_wall) - T_STOP_WALL) < 2.0 * dt


def test_rolling_sphere_stop_time_twin(rolling_on_wall):
    dt = rolling_on_wall["dt"]
    t_wrong = V0 / (5.0 / 7.0 * 1.01 * MU_R * G)     # 1 % on mu_r: 1.4 ms = 86 dt
    assert abs(_wall_stop_time(rolling_on_wall) - t_wrong) > 2.0 * dt


# at rest: without the limiter the spin would flip every step with amplitude M dt / I; the
# bound is 1 % of that. After the stop the sphere still rocks on its tangential spring (the
# force it held while decelerating), with the spin locked to ~F R dt / I and damped by eta_t
# (time constant ~3 ms): the window starts 20 ms after the stop.
def _wall_flip_amplitude(dt):
    return MU_R * R * MASS * G * dt / INERTIA


def _wall_rest(run):
    t, v, w = run["t"], run["v"], run["w"]
    after = t > T_STOP_WALL + 2.0 * run["dt"]
    late = t > T_STOP_WALL + 0.02
    return float(np.max(np.abs(w[late]))), _flip_fraction(w[after]), float(np.max(np.abs(v[late])))


def test_rolling_sphere_stays_at_rest_without_flipping(rolling_on_wall):
    w_max, flips, v_max = _wall_rest(rolling_on_wall)
    bound = 0.01 * _wall_flip_amplitude(rolling_on_wall["dt"])
    assert w_max < bound
    assert v_max < 1.0e-4 * V0                      # the centre at rest too
    assert flips < 0.05                              # a slow rocking, not a step-wise flip


def test_rolling_sphere_rest_twin(rolling_on_wall):
    w_max, flips, _ = _wall_rest(rolling_on_wall)
    dt = rolling_on_wall["dt"]
    bound = 0.01 * _wall_flip_amplitude(dt)
    # the unlimited model's prediction at rest: the spin alternating every step about zero
    # with amplitude ~M dt / I / 2, outside the tolerance of what is measured
    assert abs(w_max - 0.5 * _wall_flip_amplitude(dt)) > bound
    # and the same checks applied to model A without the limiter (i_eff = inf), stepped on
    # the spin alone from a small residual, fail: it flips every step
    w_limited = _spin_steps(INERTIA, dt)
    w_unlimited = _spin_steps(math.inf, dt)
    assert np.max(np.abs(w_limited)) < bound and _flip_fraction(w_limited) < 0.05
    assert np.max(np.abs(w_unlimited)) > bound and _flip_fraction(w_unlimited) > 0.05


def _spin_steps(i_eff, dt, steps=200):
    """Spin of a sphere at rest on a wall under the rolling torque alone, stepped by the
    symplectic Euler update w += M / I dt from 0.3 M dt / I."""
    w = 0.3 * _wall_flip_amplitude(dt)
    out = np.empty(steps)
    for k in range(steps):
        _, my, _ = rolling_torque(0.0, w, 0.0, MU_R, R, MASS * G, i_eff, dt)
        w += my / INERTIA * dt
        out[k] = w
    return out


# ---------------------------------------------------------------------------------------------
# the pair: two stacked spheres rolling on each other
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rolling_pair():
    pp = LinearSpringDashpot(k_n=K_N, restitution=E, friction=MU, rolling_friction=MU_R)
    pw = LinearSpringDashpot(k_n=K_N, restitution=E, friction=0.0, rolling_friction=0.0)
    sim = _sim(pp, pw)
    z_low = R - 2.0 * MASS * G / K_N                 # static overlaps: 2 m g on the wall,
    z_up = z_low + 2.0 * R - MASS * G / K_N          # m g between the spheres
    ids = sim.add_particles([[0.0, 0.0, z_low], [0.0, 0.0, z_up]], R,
                            omega=[[-W0, 0.0, 0.0], [W0, 0.0, 0.0]])
    dt = sim.dt
    steps = int((T_STOP_PAIR + 0.03) / dt)
    t, w_up, w_low = np.empty(steps), np.empty((steps, 3)), np.empty((steps, 3))
    for k in range(steps):
        sim.step(dt)
        st = sim.state
        t[k] = sim.time
        w_low[k] = st.omega[st.index_of_id[ids[0]]]
        w_up[k] = st.omega[st.index_of_id[ids[1]]]
    return {"dt": dt, "t": t, "w_rel": w_up[:, 0] - w_low[:, 0], "w_up": w_up, "w_low": w_low}


TOL_RATE = 1.0e-8       # relative: only the rolling torque acts, so w_rel is exactly linear


def _pair_rate(run):
    t, w_rel = run["t"], run["w_rel"]
    sel = t < 0.9 * T_STOP_PAIR
    return -np.polyfit(t[sel], w_rel[sel], 1)[0]


def test_pair_relative_spin_decays_at_mu_r_rstar_fn_over_ieff(rolling_pair):
    rate = _pair_rate(rolling_pair)
    assert abs(rate - RATE_PAIR) < TOL_RATE * RATE_PAIR
    # the tangential force stayed zero: the spins stay opposite and about x only
    w_up, w_low = rolling_pair["w_up"], rolling_pair["w_low"]
    assert np.max(np.abs(w_up[:, 0] + w_low[:, 0])) < 1.0e-12 * W0
    assert np.max(np.abs(w_up[:, 1:])) < 1.0e-12 * W0
    assert np.max(np.abs(w_low[:, 1:])) < 1.0e-12 * W0


def test_pair_decay_twin(rolling_pair):
    rate = _pair_rate(rolling_pair)
    wrong_mu = 1.01 * RATE_PAIR
    wrong_inertia = MU_R * (0.5 * R) * MASS * G / INERTIA    # I instead of I_eff = I/2
    wrong_radius = MU_R * R * MASS * G / (0.5 * INERTIA)     # R instead of R* = R/2
    for ref in (wrong_mu, wrong_inertia, wrong_radius):
        assert abs(rate - ref) > TOL_RATE * ref


def _pair_stop_time(run):
    k = int(np.argmax(np.abs(run["w_rel"]) <= 1.0e-12 * W0))
    assert abs(run["w_rel"][k]) <= 1.0e-12 * W0, "the relative spin did not stop"
    return run["t"][k]


def test_pair_stops_at_predicted_time(rolling_pair):
    # 2 dt: the crossing lies between steps (<= 1 dt), the limiter zeroes w_rel the step after
    dt = rolling_pair["dt"]
    assert abs(_pair_stop_time(rolling_pair) - T_STOP_PAIR) < 2.0 * dt


def test_pair_stop_time_twin(rolling_pair):
    dt = rolling_pair["dt"]
    assert abs(_pair_stop_time(rolling_pair) - T_STOP_PAIR / 1.01) > 2.0 * dt


def test_pair_stays_at_rest(rolling_pair):
    # the limiter brings w_rel to zero (round-off) in one step, and nothing else acts on it
    t, w_rel = rolling_pair["t"], rolling_pair["w_rel"]
    after = t > _pair_stop_time(rolling_pair)
    flip = MU_R * 0.5 * R * MASS * G * rolling_pair["dt"] / (0.5 * INERTIA)
    assert np.max(np.abs(w_rel[after])) < 1.0e-6 * flip
    assert np.max(np.abs(rolling_pair["w_up"][after])) < 1.0e-6 * flip


def test_pair_rest_twin(rolling_pair):
    # model A without the limiter predicts w_rel alternating at ~M dt / I_eff at rest
    t, w_rel = rolling_pair["t"], rolling_pair["w_rel"]
    after = t > _pair_stop_time(rolling_pair)
    flip = MU_R * 0.5 * R * MASS * G * rolling_pair["dt"] / (0.5 * INERTIA)
    assert abs(np.max(np.abs(w_rel[after])) - 0.5 * flip) > 1.0e-6 * flip


# ---------------------------------------------------------------------------------------------
# the limiter at the body level: one step of the rolling torque alone never reverses w_rel
# ---------------------------------------------------------------------------------------------

DT = 1.0e-5             # [s]
DELTA = 1.0e-5          # [m]


def _lsd_row(mu_roll):
    law = LinearSpringDashpot(k_n=K_N, restitution=E, friction=MU, rolling_friction=mu_roll)
    cm = ContactModel(law, law)
    pp, pw = cm.tables([Material("glass", RHO)])
    return cm.model, pp[0, 0], pw[0, cm.wall_material_index("wall")]


def _twisting_pair(w_i, ri=R, rj=1.5 * R, w_j=0.0):
    """i below j along z, spinning about the normal: no tangential force, only rolling."""
    model, row, _ = _lsd_row(MU_R)
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, ri + rj - DELTA]])
    v = np.zeros((2, 3))
    omega = np.array([[0.0, 0.0, w_i], [0.0, 0.0, w_j]])
    radius = np.array([ri, rj])
    mass = RHO * 4.0 / 3.0 * math.pi * radius ** 3
    d = x[1] - x[0]
    out = particle_pair(0, 1, d[0], d[1], d[2], float(d @ d), x, v, omega, radius, mass,
                        row, model, 0.0, 0.0, 0.0, DT)
    inertia = 0.4 * mass * radius ** 2
    return out, inertia, radius, mass


def test_pair_limiter_stops_relative_spin_in_one_step():
    # threshold of the cap: |w_rel| = mu_r R* |F_n| dt / I_eff; below it the step zeroes w_rel
    _, inertia, radius, _ = _twisting_pair(1.0)
    i_eff = inertia[0] * inertia[1] / (inertia[0] + inertia[1])
    r_star = radius[0] * radius[1] / (radius[0] + radius[1])
    w_cap = MU_R * r_star * K_N * DELTA * DT / i_eff
    for w in (0.5 * w_cap, 0.999 * w_cap):
        out, inertia, _, _ = _twisting_pair(w)
        ti, tj = out[6], out[9]
        assert abs(ti - (-w * i_eff / DT)) < 1.0e-12 * abs(ti)
        assert abs(tj + ti) < 1.0e-15 * abs(ti)
        w_rel_after = (w + ti / inertia[0] * DT) - (0.0 + tj / inertia[1] * DT)
        assert abs(w_rel_after) < 1.0e-12 * w
    # above the threshold: model A unchanged, |M| = mu_r R* |F_n|
    out, _, _, _ = _twisting_pair(10.0 * w_cap)
    assert abs(out[6] + MU_R * r_star * K_N * DELTA) < 1.0e-12 * MU_R * r_star * K_N * DELTA
    assert abs(out[4]) == 0.0 and abs(out[5]) == 0.0


def test_pair_limiter_twin():
    # the cap with the wrong inertia (I_i alone, or I_i + I_j) is outside the tolerance
    w = 1.0e-4
    out, inertia, _, _ = _twisting_pair(w)
    ti = out[6]
    for wrong in (inertia[0], inertia[0] + inertia[1]):
        assert abs(ti - (-w * wrong / DT)) > 1.0e-12 * abs(ti)
    # and model A without the limiter reverses w_rel within the step
    i_eff = inertia[0] * inertia[1] / (inertia[0] + inertia[1])
    r_star = R * 1.5 * R / (2.5 * R)
    _, _, mz = rolling_torque(0.0, 0.0, w, MU_R, r_star, K_N * DELTA, math.inf, DT)
    assert w + mz / i_eff * DT < -1.0e-12 * w


def _wall_spin(w):
    model, _, row = _lsd_row(MU_R)
    v = np.zeros((1, 3))
    omega = np.array([[0.0, 0.0, w]])               # about the wall normal: twisting only
    radius = np.array([R])
    mass = np.array([MASS])
    return wall_contact(0, 0.0, 0.0, -1.0, DELTA, 0.0, 0.0, 0.0, v, omega, radius, mass, row,
                        model, 0.0, 0.0, 0.0, DT)


def test_wall_limiter_uses_the_particle_inertia():
    w_cap = MU_R * R * K_N * DELTA * DT / INERTIA
    w = 0.5 * w_cap
    tz = _wall_spin(w)[5]
    assert abs(tz - (-w * INERTIA / DT)) < 1.0e-12 * abs(tz)
    assert abs(w + tz / INERTIA * DT) < 1.0e-12 * w
    tz = _wall_spin(3.0 * w_cap)[5]
    assert abs(tz + MU_R * R * K_N * DELTA) < 1.0e-12 * MU_R * R * K_N * DELTA


def test_wall_limiter_twin():
    w = 0.5 * MU_R * R * K_N * DELTA * DT / INERTIA
    tz = _wall_spin(w)[5]
    # the rolling inertia about the contact point (7/5 m R^2) is not what one step needs
    assert abs(tz - (-w * 3.5 * INERTIA / DT)) > 1.0e-12 * abs(tz)
    # nor the unlimited magnitude
    assert abs(tz + MU_R * R * K_N * DELTA) > 1.0e-12 * abs(tz)
