"""Closed-form references (grainflow.cases.analytic) against independent checks.

LSD and Hertz: fine ODE integration (scipy solve_ivp). Oblique impact: step-wise impulse
integration of the rigid-body collision, plus the MFiX DEM05 LSD reference data. Haff: the MFIX-Exa
HCS number and the kinetic-theory cooling ODE. Tolerances are absolute unless stated.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from grainflow.cases import analytic as an
from grainflow.cases import reference_data as ref

# ---------------------------------------------------------------------------------------------
# LSD (VALIDATION.md s.1)
# ---------------------------------------------------------------------------------------------

K_N, M_EFF, V0 = 1.0e5, 2.0e-3, 1.5  # [N/m], [kg], [m/s]


def _integrate_lsd(eta_n, clip_tension):
    """Integrate m x'' = -(k x + eta x') from x=0, x'=V0 until the contact ends.

    Without clipping the contact ends at x = 0; with clipping when k x + eta x' = 0 (x > 0).
    Returns (end time, end velocity, solution object)."""

    def rhs(_, y):
        return [y[1], -(K_N * y[0] + eta_n * y[1]) / M_EFF]

    def overlap_zero(_, y):
        return y[0]

    def force_zero(_, y):
        return K_N * y[0] + eta_n * y[1]

    event = force_zero if clip_tension else overlap_zero
    event.terminal, event.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, V0], method="DOP853", rtol=1e-11, atol=1e-14,
                    events=event, dense_output=True, first_step=1e-9)
    return sol.t_events[0][0], sol.y_events[0][0][1], sol


@pytest.mark.parametrize("e", [0.95, 0.7, 0.3, 0.05])
def test_lsd_collision_time_and_restitution_match_ode(e):
    eta = an.lsd_damping_from_restitution(K_N, M_EFF, e)
    t_end, v_end, sol = _integrate_lsd(eta, clip_tension=False)
    t_c = an.lsd_collision_time(K_N, M_EFF, eta)
    assert abs(t_c - t_end) < 1e-8 * t_c
    assert abs(an.lsd_restitution(K_N, M_EFF, eta) - (-v_end / V0)) < 1e-7
    # damping formula is the inverse of exp(-gamma t_c)
    assert abs(an.lsd_restitution(K_N, M_EFF, eta) - e) < 1e-12
    t = np.linspace(0.0, t_c, 41)
    delta_ode = sol.sol(t)[0]
    delta_max = np.max(np.abs(delta_ode))
    assert np.max(np.abs(an.lsd_overlap(t, V0, K_N, M_EFF, eta) - delta_ode)) < 1e-7 * delta_max


@pytest.mark.parametrize("e", [0.95, 0.7, 0.3, 0.05, 0.01])
def test_lsd_clipped_contact_matches_ode(e):
    # both branches: gamma < omega_0/sqrt(2) for e > exp(-pi) = 0.043, gamma > it for e = 0.01
    eta = an.lsd_damping_from_restitution(K_N, M_EFF, e)
    t_end, v_end, _ = _integrate_lsd(eta, clip_tension=True)
    t_star = an.lsd_collision_time_clipped(K_N, M_EFF, eta)
    e_clip = an.lsd_restitution_clipped(K_N, M_EFF, eta)
    assert abs(t_star - t_end) < 1e-6 * t_star
    assert abs(e_clip - (-v_end / V0)) < 1e-7
    # clipping ends the contact earlier and gives back more energy (VALIDATION.md s.1)
    assert t_star < an.lsd_collision_time(K_N, M_EFF, eta)
    assert e_clip > e
    # Schwager & Poeschel (2007): the clipped restitution equals exp(-gamma t*)
    gamma = eta / (2 * M_EFF)
    assert abs(e_clip - math.exp(-gamma * t_star)) < 1e-12


def test_lsd_elastic_limits():
    t_c = an.lsd_collision_time(K_N, M_EFF, 0.0)
    assert abs(t_c - math.pi * math.sqrt(M_EFF / K_N)) < 1e-15
    assert abs(an.lsd_collision_time_clipped(K_N, M_EFF, 0.0) - t_c) < 1e-15
    assert abs(an.lsd_restitution_clipped(K_N, M_EFF, 0.0) - 1.0) < 1e-12


def test_lsd_rejects_overdamped_contact():
    with pytest.raises(ValueError):
        an.lsd_collision_time(K_N, M_EFF, 2.0 * math.sqrt(K_N * M_EFF))


# ---------------------------------------------------------------------------------------------
# Oblique impact, rigid-body limit (VALIDATION.md s.2)
# ---------------------------------------------------------------------------------------------


def _impulse_integration(theta, mu, e, steps=4000):
    """Rigid sphere (I = 2/5 m R^2, m = R = v = 1) on a wall: apply the normal impulse
    (1+e) cos(theta) in small steps with Coulomb friction opposing the contact-point slip,
    friction limited so that it never reverses the slip. Returns (v_t', omega' R)."""
    v_t, omega_R = np.sin(theta), np.zeros_like(theta)
    dP = (1.0 + e) * np.cos(theta) / steps
    for _ in range(steps):
        slip = v_t - omega_R  # contact-point velocity; rolling when zero
        # friction impulse that would bring slip to zero: d(slip) = -dF (1 + 5/2)
        dF = np.minimum(mu * dP, np.abs(slip) / 3.5) * np.sign(slip)
        v_t = v_t - dF
        omega_R = omega_R + 2.5 * dF
    return v_t, omega_R


def test_oblique_rigid_body_matches_impulse_integration():
    mu, e = 0.3, 0.7
    theta = np.radians(np.linspace(2.0, 85.0, 60))
    res = an.oblique_rigid_body(theta, mu, e)
    v_t, omega_R = _impulse_integration(theta, mu, e)
    assert np.max(np.abs(res["vt_ratio"] - v_t / np.sin(theta))) < 2e-3
    assert np.max(np.abs(res["omega_times_R_over_v"] - omega_R)) < 2e-3
    rebound = np.arctan2(v_t, e * np.cos(theta))
    assert np.max(np.abs(res["rebound_angle_rad"] - rebound)) < 2e-3


def test_oblique_critical_angle_and_continuity():
    mu, e = 0.092, 1.0
    theta_c = an.oblique_critical_angle(mu, e)
    assert abs(math.degrees(theta_c) - 32.8) < 0.05
    eps = 1e-9
    below = an.oblique_rigid_body(theta_c - eps, mu, e)
    above = an.oblique_rigid_body(theta_c + eps, mu, e)
    for key in ("vt_ratio", "omega_times_R_over_v", "rebound_angle_rad"):
        assert abs(float(above[key]) - float(below[key])) < 1e-8
    assert abs(float(below["vt_ratio"]) - 5.0 / 7.0) < 1e-12


def test_oblique_frictionless_and_normal_incidence():
    theta = np.radians([0.0, 30.0, 60.0])
    res = an.oblique_rigid_body(theta, 0.0, 0.8)
    assert np.all(np.abs(res["vt_ratio"] - 1.0) < 1e-15)
    assert np.all(np.abs(res["omega_times_R_over_v"]) < 1e-15)
    res = an.oblique_rigid_body(0.0, 0.092, 1.0)
    assert abs(float(res["omega_times_R_over_v"])) < 1e-15
    assert abs(float(res["rebound_angle_rad"])) < 1e-15


def test_oblique_rigid_body_agrees_with_mfix_lsd_reference():
    # MFiX DEM05 (e = 1, mu = 0.092, d = 5 mm, v = 3.9 m/s): the LSD result lies close to the
    # rigid-body limit at all angles (differences are tangential elasticity).
    data = ref.oblique_mfix_lsd_reference()
    theta = np.radians(data["impact_angle_deg"])
    res = an.oblique_rigid_body(theta, 0.092, 1.0)
    v, R = 3.9, 2.5e-3
    assert np.max(np.abs(res["vt_ratio"] - data["tangential_restitution"])) < 0.01
    omega = res["omega_times_R_over_v"] * v / R
    rel = np.abs(omega - data["angular_velocity_rad_per_s"]) / omega
    assert np.max(rel) < 0.03
    rebound_deg = np.degrees(res["rebound_angle_rad"])
    assert np.max(np.abs(rebound_deg - data["rebound_angle_centre_deg"])) < 0.05


def test_kharaz_experiment_loads_three_curves():
    exp = ref.oblique_kharaz_experiment()
    assert set(exp) == {"tangential_restitution", "angular_velocity", "rebound_angle"}
    for curve in exp.values():
        angles = curve["impact_angle_from_normal_deg"]
        assert angles.ndim == 1 and len(angles) >= 7 and np.all(np.diff(angles) > 0)


# ---------------------------------------------------------------------------------------------
# Hertz (VALIDATION.md s.3)
# ---------------------------------------------------------------------------------------------


def test_hertz_impact_matches_ode():
    # 5 mm alumina sphere on glass (Kharaz set-up), wall: m* = m, R* = R
    R, rho, v = 2.5e-3, 4000.0, 3.9
    m = rho * 4.0 / 3.0 * math.pi * R**3
    E_star = float(an.hertz_effective_modulus(380e9, 0.23, 70e9, 0.25))
    R_star = float(an.effective_radius(R))
    m_eff = float(an.effective_mass(m))
    stiffness = 4.0 / 3.0 * E_star * math.sqrt(R_star)

    def rhs(_, y):
        return [y[1], -stiffness * max(y[0], 0.0) ** 1.5 / m_eff]

    def separated(_, y):
        return y[0]

    separated.terminal, separated.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 1e-3), [0.0, v], method="DOP853", rtol=1e-11, atol=1e-16,
                    events=separated, dense_output=True, first_step=1e-12)
    t_c_ode = sol.t_events[0][0]
    t = np.linspace(0.0, t_c_ode, 4001)
    delta_max_ode = np.max(sol.sol(t)[0])
    t_c = an.hertz_contact_time(m_eff, v, E_star, R_star)
    delta_max = an.hertz_max_overlap(m_eff, v, E_star, R_star)
    assert abs(t_c - t_c_ode) < 1e-6 * t_c
    assert abs(delta_max - delta_max_ode) < 1e-6 * delta_max
    assert abs(an.hertz_peak_force(m_eff, v, E_star, R_star)
               - stiffness * delta_max_ode**1.5) < 1e-5 * stiffness * delta_max**1.5
    assert abs(an.HERTZ_TIME_COEFFICIENT - 2.868) < 5e-4


def test_hertz_and_mindlin_moduli():
    E, nu = 70e9, 0.25
    # identical materials: E* = E / (2 (1 - nu^2)); G* = G / (2 (2 - nu)), G = E / (2 (1 + nu))
    assert abs(an.hertz_effective_modulus(E, nu, E, nu) - E / (2 * (1 - nu**2))) < 1e-6 * E
    G = E / (2 * (1 + nu))
    assert abs(an.mindlin_effective_shear_modulus(E, nu, E, nu) - G / (2 * (2 - nu))) < 1e-6 * G
    # rigid wall (E2 = inf) keeps only the sphere's compliance
    assert abs(an.hertz_effective_modulus(E, nu) - E / (1 - nu**2)) < 1e-6 * E
    assert abs(an.mindlin_effective_shear_modulus(E, nu) - G / (2 - nu)) < 1e-6 * G
    # two different materials, shear-modulus form [(2-nu1)/G1 + (2-nu2)/G2]^-1
    E2, nu2 = 380e9, 0.23
    G2 = E2 / (2 * (1 + nu2))
    expected = 1.0 / ((2 - nu) / G + (2 - nu2) / G2)
    assert abs(an.mindlin_effective_shear_modulus(E, nu, E2, nu2) - expected) < 1e-6 * expected
    assert abs(an.effective_radius(1e-3, 3e-3) - 0.75e-3) < 1e-15
    assert abs(an.effective_mass(2.0, 6.0) - 1.5) < 1e-15


# ---------------------------------------------------------------------------------------------
# Haff's law (VALIDATION.md s.4)
# ---------------------------------------------------------------------------------------------


def test_haff_tau_matches_mfix_exa_hcs():
    tau = an.haff_time_constant(0.8, 0.010, 100e-6, 0.1)
    assert abs(tau - 0.038) < 5e-4


def test_carnahan_starling_g0_matches_equation_of_state():
    # Carnahan-Starling: Z = (1 + phi + phi^2 - phi^3)/(1 - phi)^3 = 1 + 4 phi g0
    phi = np.linspace(0.0, 0.6, 13)
    Z = (1 + phi + phi**2 - phi**3) / (1 - phi) ** 3
    assert np.max(np.abs(1 + 4 * phi * an.carnahan_starling_g0(phi) - Z)) < 1e-12


def test_haff_temperature_solves_kinetic_cooling_ode():
    # Enskog cooling of smooth inelastic spheres with a Maxwellian: energy lost per unit volume
    # and time = 2 m sqrt(pi) (1 - e^2) n^2 g0 d^2 T^(3/2), hence
    # dT/dt = -(8/sqrt(pi)) (1 - e^2) phi g0 T^(3/2) / d.
    e, phi, d, T0 = 0.85, 0.08, 1e-3, 0.02
    g0 = float(an.carnahan_starling_g0(phi))
    zeta = 8.0 / math.sqrt(math.pi) * (1 - e**2) * phi * g0 / d
    tau = an.haff_time_constant(e, phi, d, T0)
    t = np.linspace(0.0, 5 * tau, 11)
    sol = solve_ivp(lambda _, T: -zeta * T**1.5, (0.0, t[-1]), [T0], t_eval=t,
                    rtol=1e-10, atol=1e-14)
    assert np.max(np.abs(an.haff_temperature(t, T0, tau) - sol.y[0])) < 1e-8 * T0


# ---------------------------------------------------------------------------------------------
# Beverloo (VALIDATION.md s.5)
# ---------------------------------------------------------------------------------------------


def test_beverloo_values_and_scaling():
    # MFIX-Exa hopper: orifice radius 0.49 mm, d = 100 um, rho_b = 0.6 * 1000
    W = an.beverloo_circular(600.0, 0.98e-3, 100e-6)
    hand = 0.58 * 600.0 * math.sqrt(9.81) * (0.98e-3 - 1.4e-4) ** 2.5
    assert abs(W - hand) < 1e-12 * hand
    assert abs(W - 2.229e-5) < 0.005e-5
    # doubling the effective aperture multiplies the rate by 2^(5/2) (circle), 2^(3/2) (slot)
    d = 1e-3
    ratio = an.beverloo_circular(600.0, 2 * (0.01 - 1.4 * d) + 1.4 * d, d) / an.beverloo_circular(
        600.0, 0.01, d)
    assert abs(ratio - 2**2.5) < 1e-9
    slot = an.beverloo_slot(600.0, 0.01, 0.05, d)
    assert abs(slot - 1.03 * 600.0 * math.sqrt(9.81) * 0.05 * (0.01 - 1.4 * d) ** 1.5) < 1e-12
    with pytest.raises(ValueError):
        an.beverloo_circular(600.0, 1e-3, 1e-3)
