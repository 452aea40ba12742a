"""The contact bodies called directly (Numba njit functions, callable from Python):
physics.spring_dashpot.contact_force, kernels.pair_body.particle_pair, wall_contact and
plane_wall_contact, against independent NumPy evaluations of their equations.

Tolerances are absolute, scaled by the size of the quantity compared (round-off of a few
operations: 1e-12 relative). Each group has a must-fail twin: a perturbed prediction (a
missing term, a wrong sign or radius) lies outside the tolerance.
"""

import math

import numpy as np
import pytest

from grainflow.geometry.walls import PlaneWall
from grainflow.kernels.pair_body import particle_pair, plane_wall_contact, wall_contact
from grainflow.kernels.records import ANY_LAW, LINEAR_SLIDING
from grainflow.materials import ContactModel, LinearSpringDashpot, Material
from grainflow.physics.lsd import lsd_coefficients
from grainflow.physics.pair_parameters import P_DAMP, P_ETAT_RATIO, P_KN, P_KT_RATIO, P_MU
from grainflow.physics.spring_dashpot import contact_force

REL = 1.0e-12
DT = 1.0e-5                                          # [s]
K_N, ETA_N, K_T, ETA_T, MU = 1.0e4, 0.8, 2.0e3, 0.3, 0.3
N = np.array([1.0, 2.0, 2.0]) / 3.0                 # unit normal, not along an axis
DELTA = 2.0e-5                                       # [m]


def _close(a, b, tol):
    return float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float)))) < tol


def _tangential(vec, n=N):
    vec = np.asarray(vec, float)
    return vec - (vec @ n) * n


def _perpendicular(n=N):
    """Two unit vectors spanning the plane normal to n."""
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _call(vr, h, dt=DT, mu=MU, delta=DELTA, n=N):
    out = contact_force(delta, n[0], n[1], n[2], vr[0], vr[1], vr[2], h[0], h[1], h[2], dt,
                        K_N, ETA_N, K_T, ETA_T, mu)
    return np.array(out[:3]), out[3], np.array(out[4:])


def _reference(vr, h, dt=DT, mu=MU, delta=DELTA, n=N):
    """Force, |F_n| and spring of the Coulomb-capped spring-dashpot, written out in NumPy."""
    vr, h = np.asarray(vr, float), np.asarray(h, float)
    vn = vr @ n
    vt = vr - vn * n
    fn = -(K_N * delta + ETA_N * vn)
    h_new = h - (h @ n) * n + vt * dt
    ft = -K_T * h_new - ETA_T * vt
    capped = np.linalg.norm(ft) > mu * abs(fn)
    if capped:
        ft = ft * (mu * abs(fn) / np.linalg.norm(ft))
        h_new = -(ft + ETA_T * vt) / K_T
    return fn * n + ft, abs(fn), h_new, ft, vt, capped


# ---------------------------------------------------------------------------------------------
# contact_force: Coulomb cap, spring reset, no cap when sticking, tangent-plane projection
# ---------------------------------------------------------------------------------------------

E1, E2 = _perpendicular()
VR_SLIDE = 0.4 * E1 - 0.1 * E2 - 0.05 * N           # [m/s], approaching (vn < 0)
H_SLIDE = 2.0e-4 * E1 + 1.0e-4 * E2                 # [m], in-plane, beyond the cap
VR_STICK = 1.0e-3 * E1 + 2.0e-4 * E2 + 0.02 * N
H_STICK = 1.0e-7 * E1 - 3.0e-7 * E2


def test_sliding_force_is_capped_and_spring_reset():
    f, fn_mag, h = _call(VR_SLIDE, H_SLIDE)
    f_ref, fn_ref, h_ref, ft_ref, vt, capped = _reference(VR_SLIDE, H_SLIDE)
    assert capped
    fn_vec = (f @ N) * N
    ft = f - fn_vec
    assert abs(fn_mag - fn_ref) < REL * fn_ref
    assert abs(fn_mag - (K_N * DELTA + ETA_N * (VR_SLIDE @ N))) < REL * fn_ref
    assert abs(np.linalg.norm(ft) - MU * fn_mag) < REL * MU * fn_mag     # |F_t| = mu |F_n|
    assert _close(f, f_ref, REL * fn_ref)
    # the trial force's direction is kept
    trial = -K_T * (H_SLIDE + vt * DT) - ETA_T * vt
    assert _close(ft / np.linalg.norm(ft), trial / np.linalg.norm(trial), REL)
    # spring reset consistent with the capped force: xi = -(F_t + eta_t v_t) / k_t
    scale = np.linalg.norm(h_ref)
    assert _close(h, -(ft + ETA_T * vt) / K_T, REL * scale)
    assert _close(-K_T * h - ETA_T * vt, ft, REL * MU * fn_mag)


def test_sliding_twin():
    f, fn_mag, h = _call(VR_SLIDE, H_SLIDE)
    _, _, _, ft_ref, vt, _ = _reference(VR_SLIDE, H_SLIDE)
    ft = f - (f @ N) * N
    # the uncapped trial force, and a reset without the dashpot term, are outside tolerance
    trial = -K_T * (H_SLIDE + vt * DT) - ETA_T * vt
    assert abs(np.linalg.norm(trial) - MU * fn_mag) > REL * MU * fn_mag
    assert not _close(h, -ft / K_T, REL * np.linalg.norm(h))
    # and so is a cap on the elastic normal force alone (k_n delta, without the dashpot)
    assert abs(np.linalg.norm(ft) - MU * K_N * DELTA) > REL * MU * fn_mag


def test_sticking_force_is_not_capped():
    f, fn_mag, h = _call(VR_STICK, H_STICK)
    f_ref, fn_ref, h_ref, ft_ref, vt, capped = _reference(VR_STICK, H_STICK)
    assert not capped
    ft = f - (f @ N) * N
    assert np.linalg.norm(ft) < MU * fn_mag
    h_expected = H_STICK + vt * DT                    # in-plane spring: advanced by v_t dt
    assert _close(h, h_expected, REL * np.linalg.norm(h_expected))
    assert _close(ft, -K_T * h_expected - ETA_T * vt, REL * np.linalg.norm(ft))
    assert _close(f, f_ref, REL * fn_ref)


def test_sticking_twin():
    f, fn_mag, h = _call(VR_STICK, H_STICK)
    ft = f - (f @ N) * N
    assert abs(np.linalg.norm(ft) - MU * fn_mag) > REL * MU * fn_mag   # not at the cap
    # the normal relative velocity must not advance the spring
    _, _, _, _, vt, _ = _reference(VR_STICK, H_STICK)
    assert not _close(h, H_STICK + np.asarray(VR_STICK) * DT, REL * np.linalg.norm(h))


H_TILTED = 1.0e-7 * E1 + 4.0e-7 * N                 # a spring with a normal component


def test_spring_is_projected_onto_the_tangent_plane_before_advancing():
    f, fn_mag, h = _call(VR_STICK, H_TILTED)
    _, _, _, _, vt, capped = _reference(VR_STICK, H_TILTED)
    assert not capped
    h_expected = H_TILTED - (H_TILTED @ N) * N + vt * DT
    scale = np.linalg.norm(H_TILTED)
    assert _close(h, h_expected, REL * scale)
    assert abs(h @ N) < REL * scale                   # the new spring lies in the plane
    ft = f - (f @ N) * N
    assert _close(ft, -K_T * h_expected - ETA_T * vt, REL * np.linalg.norm(ft))
    # |F_n| is untouched by the spring's normal part
    assert abs(fn_mag - (K_N * DELTA + ETA_N * (VR_STICK @ N))) < REL * fn_mag


def test_projection_twin():
    _, _, h = _call(VR_STICK, H_TILTED)
    _, _, _, _, vt, _ = _reference(VR_STICK, H_TILTED)
    scale = np.linalg.norm(H_TILTED)
    assert not _close(h, H_TILTED + vt * DT, REL * scale)          # advanced unprojected
    # rescaling to the old length after projection (rotating the spring) is not what it does
    rotated = _tangential(H_TILTED) * (scale / np.linalg.norm(_tangential(H_TILTED)))
    assert not _close(h, rotated + vt * DT, REL * scale)


# ---------------------------------------------------------------------------------------------
# particle_pair: tangential force, torques on i and j, action and reaction
# ---------------------------------------------------------------------------------------------

RI, RJ = 1.0e-3, 1.6e-3                              # [m]
RHO = 2500.0


def _row(friction=MU, mu_roll=0.0):
    law = LinearSpringDashpot(k_n=K_N, restitution=0.7, friction=friction,
                              rolling_friction=mu_roll)
    cm = ContactModel(law, law)
    pp, pw = cm.tables([Material("glass", RHO)])
    return cm.model, pp[0, 0], pw[0, cm.wall_material_index("wall")]


def _pair_state(vi, vj, wi, wj, n=N, delta=DELTA):
    x = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    x[1] = x[0] + (RI + RJ - delta) * n
    v = np.array([vi, vj], float)
    omega = np.array([wi, wj], float)
    radius = np.array([RI, RJ])
    mass = RHO * 4.0 / 3.0 * math.pi * radius ** 3
    return x, v, omega, radius, mass


def _pair(i, j, x, v, omega, radius, mass, h, friction=MU):
    model, row, _ = _row(friction)
    d = x[j] - x[i]
    out = particle_pair(i, j, d[0], d[1], d[2], float(d @ d), x, v, omega, radius, mass, row,
                        model, h[0], h[1], h[2], DT)
    return {"delta": out[0], "f": np.array(out[1:4]), "ti": np.array(out[4:7]),
            "tj": np.array(out[7:10]), "h": np.array(out[10:13]), "energy": out[13]}


# a slipping contact: large tangential velocity, spins on both, a spring with history
SLIP = dict(vi=0.3 * E1 + 0.02 * N, vj=-0.1 * E2, wi=[5.0, -3.0, 2.0], wj=[-1.0, 4.0, 0.5])
H_PAIR = 5.0e-5 * E1 + 2.0e-5 * E2


def _pair_prediction(x, v, omega, radius, mass, h):
    """Force on i from contact_force with the contact-point velocity computed here."""
    model, row, _ = _row()
    m_eff = mass[0] * mass[1] / (mass[0] + mass[1])
    k_n, eta_n, k_t, eta_t = lsd_coefficients(m_eff, row[P_KN], row[P_DAMP], row[P_KT_RATIO],
                                              row[P_ETAT_RATIO])
    # velocity of i's contact point relative to j's: v_i + w_i x (R_i n) - v_j - w_j x (-R_j n)
    vr = v[0] + np.cross(omega[0], RI * N) - v[1] - np.cross(omega[1], -RJ * N)
    out = contact_force(DELTA, N[0], N[1], N[2], vr[0], vr[1], vr[2], h[0], h[1], h[2], DT,
                        k_n, eta_n, k_t, eta_t, row[P_MU])
    return np.array(out[:3]), out[3]


@pytest.fixture(scope="module")
def slipping_pair():
    st = _pair_state(**SLIP)
    out = _pair(0, 1, *st, H_PAIR)
    f_ref, fn_mag = _pair_prediction(*st, H_PAIR)
    return st, out, f_ref, fn_mag


def test_pair_force_and_torques_from_the_tangential_force(slipping_pair):
    _, out, f_ref, fn_mag = slipping_pair
    f = out["f"]
    assert abs(out["delta"] - DELTA) < REL * DELTA
    assert _close(f, f_ref, REL * fn_mag)
    ft = _tangential(f)
    assert abs(np.linalg.norm(ft) - MU * fn_mag) < REL * fn_mag        # it slips
    scale = RJ * np.linalg.norm(ft)
    # torques about the centres of the tangential force at the contact point:
    # i: (R_i n) x F_t; j: (-R_j n) x (-F_t) = R_j n x F_t
    assert _close(out["ti"], RI * np.cross(N, ft), REL * scale)
    assert _close(out["tj"], RJ * np.cross(N, ft), REL * scale)
    # the normal force has no moment about the centres
    assert abs(out["ti"] @ N) < REL * scale and abs(out["tj"] @ N) < REL * scale


def test_pair_torque_twin(slipping_pair):
    _, out, _, _ = slipping_pair
    ft = _tangential(out["f"])
    scale = RJ * np.linalg.norm(ft)
    assert not _close(out["tj"], -RJ * np.cross(N, ft), REL * scale)   # wrong sign on j
    assert not _close(out["tj"], RI * np.cross(N, ft), REL * scale)    # i's lever arm on j
    assert not _close(out["ti"], -RI * np.cross(N, ft), REL * scale)   # wrong sign on i


def test_pair_action_reaction_and_momentum_balance(slipping_pair):
    st, out, _, fn_mag = slipping_pair
    # the same contact evaluated from j's side (j as owner, its spring is -h): the force on j
    # is the exact negative, the torques are the same, the spring is negated
    back = _pair(1, 0, *st, -H_PAIR)
    assert _close(back["f"], -out["f"], REL * fn_mag)
    scale = RJ * fn_mag
    assert _close(back["ti"], out["tj"], REL * scale)
    assert _close(back["tj"], out["ti"], REL * scale)
    assert _close(back["h"], -out["h"], REL * np.linalg.norm(out["h"]))
    # linear momentum: F_i + F_j = 0
    assert _close(out["f"] + back["f"], 0.0, REL * fn_mag)
    # angular momentum about the contact point c (the middle of the overlap): the torques
    # use the lever arms R_i and R_j, not the distances to c, so the balance holds up to
    # delta n x F_t, the standard DEM choice (MFiX, LAMMPS gran/*): O(delta/R) of the torques
    x = st[0]
    c = x[0] + (RI - 0.5 * DELTA) * N
    moment = (np.cross(x[0] - c, out["f"]) + out["ti"]
              + np.cross(x[1] - c, -out["f"]) + out["tj"])
    ft = _tangential(out["f"])
    assert _close(moment, DELTA * np.cross(N, ft), REL * scale)
    assert np.linalg.norm(moment) <= DELTA * np.linalg.norm(ft) * (1.0 + REL)


def test_pair_balance_twin(slipping_pair):
    st, out, _, fn_mag = slipping_pair
    back = _pair(1, 0, *st, -H_PAIR)
    scale = RJ * fn_mag
    # reading j's torque as i's (swapped roles), or an exact angular balance, are outside
    assert not _close(back["ti"], out["ti"], REL * scale)
    x = st[0]
    c = x[0] + (RI - 0.5 * DELTA) * N
    moment = (np.cross(x[0] - c, out["f"]) + out["ti"]
              + np.cross(x[1] - c, -out["f"]) + out["tj"])
    assert not _close(moment, 0.0, REL * scale)
    # and a spring kept with the same sign from j's side gives a different force
    same_sign = _pair(1, 0, *st, H_PAIR)
    assert not _close(same_sign["f"], -out["f"], REL * fn_mag)


def test_pair_out_of_reach_is_zero():
    x, v, omega, radius, mass = _pair_state(**SLIP, delta=-1.0e-6)
    out = _pair(0, 1, x, v, omega, radius, mass, H_PAIR)
    assert out["delta"] <= 0.0
    assert np.all(out["f"] == 0.0) and np.all(out["ti"] == 0.0) and np.all(out["tj"] == 0.0)
    assert np.all(out["h"] == 0.0)                   # the spring is reset
    # twin: the same pair just touching has a force
    x, v, omega, radius, mass = _pair_state(**SLIP, delta=1.0e-6)
    assert np.linalg.norm(_pair(0, 1, x, v, omega, radius, mass, H_PAIR)["f"]) > 0.0


def _pair_variants(mu_roll, seed):
    """particle_pair of a random slipping, spinning contact with the general body and with
    the body compiled for the linear law without rolling resistance."""
    rng = np.random.default_rng(seed)
    st = _pair_state(rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3), rng.normal(0, 20, 3),
                     rng.normal(0, 20, 3), delta=DELTA * rng.uniform(0.1, 2.0))
    model, row, _ = _row(mu_roll=mu_roll)
    x = st[0]
    d = x[1] - x[0]
    h = rng.normal(0, 3e-5, 3)
    args = (0, 1, d[0], d[1], d[2], float(d @ d), *st, row, model, h[0], h[1], h[2], DT)
    return particle_pair(*args, ANY_LAW), particle_pair(*args, LINEAR_SLIDING)


@pytest.mark.parametrize("seed", range(4))
def test_linear_sliding_variant_is_the_general_body_bitwise(seed):
    general, linear = _pair_variants(0.0, seed)
    assert general == linear            # every value, bit for bit (the backend relies on it)


def test_linear_sliding_variant_twin_drops_rolling_resistance():
    # with mu_roll > 0 the variant would lose the rolling torque: the torques differ by far
    # more than round-off, which is why the backend selects it only where every mu_roll = 0
    general, linear = _pair_variants(0.1, 0)
    ti_general, ti_linear = np.array(general[4:7]), np.array(linear[4:7])
    assert np.linalg.norm(ti_general - ti_linear) > 1e-3 * np.linalg.norm(ti_general)
    assert general[1:4] == linear[1:4]                   # the forces are the same


# ---------------------------------------------------------------------------------------------
# wall_contact / plane_wall_contact
# ---------------------------------------------------------------------------------------------

WALL_NORMAL = np.array([0.0, 0.6, 0.8])              # into the domain
WALL_POINT = np.array([0.01, -0.02, 0.005])
WALL_VELOCITY = np.array([0.05, -0.02, 0.0])         # in its own plane
RW = 1.2e-3


def _sphere_on_wall(delta=DELTA):
    x = np.array([WALL_POINT + (RW - delta) * WALL_NORMAL + 0.003 * np.cross(WALL_NORMAL, E1)])
    # the centre is moved along the plane, not off it: same gap
    x[0] -= ((x[0] - WALL_POINT) @ WALL_NORMAL - (RW - delta)) * WALL_NORMAL
    v = np.array([[0.2, 0.1, -0.03]])
    omega = np.array([[30.0, -10.0, 5.0]])
    radius = np.array([RW])
    mass = RHO * 4.0 / 3.0 * math.pi * radius ** 3
    return x, v, omega, radius, mass


def _plane(x, v, omega, radius, mass, h, velocity=WALL_VELOCITY):
    model, _, row = _row()
    wall = PlaneWall(tuple(WALL_POINT), tuple(WALL_NORMAL), velocity=tuple(velocity)).row(0)
    out = plane_wall_contact(0, x, v, omega, radius, mass, row, model, wall, h[0], h[1], h[2],
                             DT)
    return {"delta": out[0], "f": np.array(out[1:4]), "t": np.array(out[4:7]),
            "h": np.array(out[7:10])}


def _wall_prediction(x, v, omega, radius, mass, h, u=WALL_VELOCITY):
    model, _, row = _row()
    n = -WALL_NORMAL                                  # from the centre towards the wall
    delta = RW - (x[0] - WALL_POINT) @ WALL_NORMAL
    k_n, eta_n, k_t, eta_t = lsd_coefficients(mass[0], row[P_KN], row[P_DAMP], row[P_KT_RATIO],
                                              row[P_ETAT_RATIO])
    vr = v[0] - u + np.cross(omega[0], RW * n)
    out = contact_force(delta, n[0], n[1], n[2], vr[0], vr[1], vr[2], h[0], h[1], h[2], DT,
                        k_n, eta_n, k_t, eta_t, row[P_MU])
    return delta, np.array(out[:3]), out[3], np.array(out[4:])


H_WALL = 3.0e-7 * E1                                  # some history (not in this plane)


def test_plane_wall_contact_force_torque_and_spring():
    st = _sphere_on_wall()
    out = _plane(*st, H_WALL)
    delta, f_ref, fn_mag, h_ref = _wall_prediction(*st, H_WALL)
    assert abs(out["delta"] - DELTA) < REL * DELTA and abs(delta - DELTA) < REL * DELTA
    assert _close(out["f"], f_ref, REL * fn_mag)
    assert _close(out["h"], h_ref, REL * np.linalg.norm(h_ref))
    n = -WALL_NORMAL
    ft = _tangential(out["f"], n)
    assert _close(out["t"], RW * np.cross(n, ft), REL * RW * fn_mag)
    # the same through wall_contact, given the contact (normal, overlap, wall velocity)
    model, _, row = _row()
    x, v, omega, radius, mass = st
    w = wall_contact(0, n[0], n[1], n[2], DELTA, *WALL_VELOCITY, v, omega, radius, mass, row,
                     model, H_WALL[0], H_WALL[1], H_WALL[2], DT)
    assert _close(np.array(w[:3]), out["f"], REL * fn_mag)
    assert _close(np.array(w[3:6]), out["t"], REL * RW * fn_mag)
    assert _close(np.array(w[6:9]), out["h"], REL * np.linalg.norm(h_ref))


def test_plane_wall_twin():
    st = _sphere_on_wall()
    out = _plane(*st, H_WALL)
    _, f_still, fn_mag, _ = _wall_prediction(*st, H_WALL, u=np.zeros(3))  # wall at rest
    assert not _close(out["f"], f_still, REL * fn_mag)
    n = -WALL_NORMAL
    ft = _tangential(out["f"], n)
    assert not _close(out["t"], RW * np.cross(WALL_NORMAL, ft), REL * RW * fn_mag)  # sign of n


def test_plane_wall_sliding_is_capped():
    x, v, omega, radius, mass = _sphere_on_wall()
    omega = np.zeros((1, 3))
    v = np.array([[2.0, 0.0, 0.0]])
    out = _plane(x, v, omega, radius, mass, np.zeros(3))
    n = -WALL_NORMAL
    fn_mag = abs(out["f"] @ n)
    assert abs(np.linalg.norm(_tangential(out["f"], n)) - MU * fn_mag) < REL * MU * fn_mag
    # twin: the uncapped trial force is far above the cap
    _, f_free, _, _ = _wall_prediction(x, v, omega, radius, mass, np.zeros(3))
    model, _, row = _row()
    vr = v[0] - WALL_VELOCITY
    vt = _tangential(vr, n)
    k_t = row[P_KT_RATIO] * row[P_KN]
    eta_t = row[P_ETAT_RATIO] * row[P_DAMP] * math.sqrt(mass[0] * row[P_KN])
    trial = -k_t * vt * DT - eta_t * vt
    assert abs(np.linalg.norm(trial) - MU * fn_mag) > REL * MU * fn_mag


def test_plane_wall_out_of_reach_is_zero():
    st = _sphere_on_wall(delta=-1.0e-6)
    out = _plane(*st, H_WALL)
    assert np.all(out["f"] == 0.0) and np.all(out["t"] == 0.0) and np.all(out["h"] == 0.0)
    # twin: touching, it pushes the sphere back into the domain
    out = _plane(*_sphere_on_wall(delta=1.0e-6), H_WALL)
    assert out["f"] @ WALL_NORMAL > 0.0
