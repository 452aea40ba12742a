"""Closed-form reference results used by the validation cases (SI units throughout).

Section numbers refer to the workplace's VALIDATION.md. All functions are plain numpy and accept
scalars or arrays (broadcasting as numpy does).
"""

from __future__ import annotations

import math

import numpy as np

# ---------------------------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------------------------


def effective_mass(m1, m2=np.inf):
    """m_eff = m1 m2 / (m1 + m2) [kg]; m2 = inf (default) gives m1 for a fixed wall."""
    m1, m2 = np.asarray(m1, dtype=float), np.asarray(m2, dtype=float)
    return m1 / (1.0 + m1 / m2)


def effective_radius(R1, R2=np.inf):
    """R* = (1/R1 + 1/R2)^-1 [m]; R2 = inf (default) for a flat wall gives R1."""
    return 1.0 / (1.0 / np.asarray(R1, dtype=float) + 1.0 / np.asarray(R2, dtype=float))


# ---------------------------------------------------------------------------------------------
# s.1  Linear spring-dashpot (LSD) normal contact, exact two-body solution
#      m_eff d2(delta)/dt2 = -(k_n delta + eta_n d(delta)/dt), delta(0) = 0, d(delta)/dt(0) = v0.
#      Standard result (e.g. Cundall & Strack 1979; MFiX DEM theory guide, Garg et al. 2012).
# ---------------------------------------------------------------------------------------------


def _lsd_rates(k_n, m_eff, eta_n):
    """(omega_0, gamma, omega_d) [1/s] of the underdamped LSD oscillator."""
    k_n, m_eff, eta_n = (np.asarray(a, dtype=float) for a in (k_n, m_eff, eta_n))
    omega_0 = np.sqrt(k_n / m_eff)
    gamma = eta_n / (2.0 * m_eff)
    if np.any(gamma >= omega_0):
        raise ValueError("LSD contact is not underdamped (eta_n >= 2 sqrt(m_eff k_n))")
    return omega_0, gamma, np.sqrt(omega_0**2 - gamma**2)


def lsd_damping_from_restitution(k_n, m_eff, e):
    """Normal damping eta_n [kg/s] that gives restitution e [-] for spring k_n [N/m], m_eff [kg].

    eta_n = 2 sqrt(m_eff k_n) |ln e| / sqrt(pi^2 + ln^2 e)   (VALIDATION.md s.1, as in MFiX).
    Inverse of lsd_restitution (contact ends at delta = 0, tensile force allowed).
    """
    log_e = np.log(np.asarray(e, dtype=float))
    return 2.0 * np.sqrt(m_eff * k_n) * np.abs(log_e) / np.sqrt(np.pi**2 + log_e**2)


def lsd_collision_time(k_n, m_eff, eta_n):
    """Contact duration t_c = pi / omega_d [s], omega_d = sqrt(k_n/m_eff - (eta_n/(2 m_eff))^2).

    Time until the overlap returns to zero (VALIDATION.md s.1).
    """
    return np.pi / _lsd_rates(k_n, m_eff, eta_n)[2]


def lsd_overlap(t, v0, k_n, m_eff, eta_n):
    """Overlap delta(t) [m] = (v0/omega_d) exp(-gamma t) sin(omega_d t), valid for 0 <= t <= t_c.

    t [s], v0 [m/s] normal approach speed, gamma = eta_n/(2 m_eff) (VALIDATION.md s.1).
    """
    _, gamma, omega_d = _lsd_rates(k_n, m_eff, eta_n)
    t = np.asarray(t, dtype=float)
    return (v0 / omega_d) * np.exp(-gamma * t) * np.sin(omega_d * t)


def lsd_overlap_rate(t, v0, k_n, m_eff, eta_n):
    """d(delta)/dt [m/s] = v0 exp(-gamma t) [cos(omega_d t) - (gamma/omega_d) sin(omega_d t)]."""
    _, gamma, omega_d = _lsd_rates(k_n, m_eff, eta_n)
    t = np.asarray(t, dtype=float)
    phase = omega_d * t
    return v0 * np.exp(-gamma * t) * (np.cos(phase) - (gamma / omega_d) * np.sin(phase))


def lsd_restitution(k_n, m_eff, eta_n):
    """Restitution e = exp(-gamma t_c) [-] when the contact ends at delta = 0 (VALIDATION.md s.1).

    The dashpot makes the force tensile during the last part of this contact.
    """
    _, gamma, omega_d = _lsd_rates(k_n, m_eff, eta_n)
    return np.exp(-gamma * np.pi / omega_d)


def lsd_collision_time_clipped(k_n, m_eff, eta_n):
    """Contact duration [s] when tensile normal force is clipped: the time t* at which the total
    repulsive force k_n delta + eta_n d(delta)/dt first returns to zero.

    Setting the force to zero in the exact solution gives tan(omega_d t*) = -2 gamma omega_d /
    (omega_0^2 - 2 gamma^2), i.e. omega_d t* = pi - atan2(2 gamma omega_d, omega_0^2 - 2 gamma^2)
    (one formula for both branches gamma <> omega_0/sqrt(2); Schwager & Poeschel, Granular Matter
    9 (2007) 465). After t* the bodies separate force-free; the geometric overlap still needs
    delta(t*)/|d(delta)/dt(t*)| to vanish, which this time does not include.
    """
    omega_0, gamma, omega_d = _lsd_rates(k_n, m_eff, eta_n)
    return (np.pi - np.arctan2(2.0 * gamma * omega_d, omega_0**2 - 2.0 * gamma**2)) / omega_d


def lsd_restitution_clipped(k_n, m_eff, eta_n):
    """Restitution v_exit/v0 [-] of the LSD contact with the tensile force clipped at the end.

    v_exit = |d(delta)/dt| at t* = lsd_collision_time_clipped(...), from the exact damped solution.
    Algebraically this equals exp(-gamma t*) (Schwager & Poeschel 2007), which is larger than the
    unclipped exp(-gamma pi/omega_d) because t* < t_c (VALIDATION.md s.1, last bullet).
    """
    t_star = lsd_collision_time_clipped(k_n, m_eff, eta_n)
    return -lsd_overlap_rate(t_star, 1.0, k_n, m_eff, eta_n)


# ---------------------------------------------------------------------------------------------
# s.2  Oblique impact of a solid sphere on a flat wall, rigid-body (impulse) limit
#      Maw, Barber & Fawcett (1976); Walton (1993); Kharaz, Gorham & Salman (2001).
# ---------------------------------------------------------------------------------------------


def oblique_rigid_body(theta_rad, mu, e):
    """Rebound of a solid sphere (I = 2/5 m R^2, no initial spin) hitting a wall at angle
    theta_rad [rad] from the normal, Coulomb friction mu [-], normal restitution e [-].

    Gross sliding throughout when tan(theta) >= (7/2) mu (1+e):
        v_t'/v_t = 1 - mu (1+e)/tan(theta),   |omega'| R/v = (5/2) mu (1+e) cos(theta)
    otherwise the sphere leaves rolling:
        v_t'/v_t = 5/7,                       |omega'| R/v = (5/7) sin(theta)
    and tan(theta_r) = (v_t'/v_t) tan(theta)/e   (VALIDATION.md s.2).

    v_t'/v_t is the ratio of the CENTRE's tangential velocity after/before (positive: same
    direction); v is the impact speed. Both branches agree at the critical angle.
    Returns dict(vt_ratio, omega_times_R_over_v, rebound_angle_rad), arrays shaped like theta.
    """
    theta = np.asarray(theta_rad, dtype=float)
    mu, e = np.asarray(mu, dtype=float), np.asarray(e, dtype=float)
    tan_theta = np.tan(theta)
    sliding = tan_theta >= 3.5 * mu * (1.0 + e)
    safe_tan = np.where(tan_theta > 0.0, tan_theta, np.inf)  # theta = 0, mu = 0: no slip, ratio 1
    vt_ratio = np.where(sliding, 1.0 - mu * (1.0 + e) / safe_tan, 5.0 / 7.0)
    omega_R_over_v = np.where(
        sliding, 2.5 * mu * (1.0 + e) * np.cos(theta), (5.0 / 7.0) * np.sin(theta)
    )
    rebound = np.arctan(vt_ratio * tan_theta / e)
    return {
        "vt_ratio": vt_ratio,
        "omega_times_R_over_v": omega_R_over_v,
        "rebound_angle_rad": rebound,
    }


def oblique_critical_angle(mu, e):
    """Incidence angle [rad] from the normal above which the sphere slides throughout:
    theta_c = atan((7/2) mu (1+e))   (VALIDATION.md s.2; 32.8 deg for mu = 0.092, e = 1)."""
    return np.arctan(3.5 * np.asarray(mu, dtype=float) * (1.0 + np.asarray(e, dtype=float)))


# ---------------------------------------------------------------------------------------------
# s.3  Hertz elastic contact (Hertz 1882; Johnson, Contact Mechanics 1985, s.11.1)
# ---------------------------------------------------------------------------------------------

# Energy conservation gives d(delta)/dt = v sqrt(1 - (delta/delta_max)^(5/2)), so
# t_c = 2 (delta_max/v) int_0^1 dx / sqrt(1 - x^(5/2)) and the integral is (2/5) B(2/5, 1/2).
# Hence t_c = HERTZ_TIME_COEFFICIENT (m*^2/(R* E*^2 v))^(1/5), coefficient 2.8683 (~2.868).
_HERTZ_INTEGRAL = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
HERTZ_TIME_COEFFICIENT = 2.0 * _HERTZ_INTEGRAL * (15.0 / 16.0) ** 0.4


def hertz_effective_modulus(E1, nu1, E2=np.inf, nu2=0.0):
    """E* = [(1 - nu1^2)/E1 + (1 - nu2^2)/E2]^-1 [Pa]; E2 = inf for a rigid wall.

    Convention of F = (4/3) E* sqrt(R*) delta^(3/2) (VALIDATION.md s.3).
    """
    E1, E2 = np.asarray(E1, dtype=float), np.asarray(E2, dtype=float)
    return 1.0 / ((1.0 - np.square(nu1)) / E1 + (1.0 - np.square(nu2)) / E2)


def mindlin_effective_shear_modulus(E1, nu1, E2=np.inf, nu2=0.0):
    """G* = [2 (2 - nu1)(1 + nu1)/E1 + 2 (2 - nu2)(1 + nu2)/E2]^-1 [Pa]
    = [(2 - nu1)/G1 + (2 - nu2)/G2]^-1 with G = E/(2 (1 + nu)); E2 = inf for a rigid wall.

    Used by Hertz-Mindlin: k_t = 8 G* sqrt(R* delta). Di Renzo & Di Maio, Chem. Eng. Sci. 59
    (2004) 525; LIGGGHTS pair gran hertz/history documentation.
    """
    E1, E2 = np.asarray(E1, dtype=float), np.asarray(E2, dtype=float)
    return 1.0 / (2.0 * (2.0 - nu1) * (1.0 + nu1) / E1 + 2.0 * (2.0 - nu2) * (1.0 + nu2) / E2)


def hertz_max_overlap(m_eff, v, E_star, R_star):
    """delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5) [m] for an elastic head-on impact at
    relative speed v [m/s] (VALIDATION.md s.3; Johnson 1985 s.11.1)."""
    return (15.0 * m_eff * np.square(v) / (16.0 * E_star * np.sqrt(R_star))) ** 0.4


def hertz_contact_time(m_eff, v, E_star, R_star):
    """t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) [s] (VALIDATION.md s.3; Johnson 1985 s.11.1).

    Uses the exact coefficient 4 (15/16)^(2/5) B(2/5,1/2)/5 = 2.8683."""
    return HERTZ_TIME_COEFFICIENT * (np.square(m_eff) / (R_star * np.square(E_star) * v)) ** 0.2


def hertz_peak_force(m_eff, v, E_star, R_star):
    """F_max = (4/3) E* sqrt(R*) delta_max^(3/2) [N] (VALIDATION.md s.3)."""
    delta_max = hertz_max_overlap(m_eff, v, E_star, R_star)
    return (4.0 / 3.0) * E_star * np.sqrt(R_star) * delta_max**1.5


# ---------------------------------------------------------------------------------------------
# s.4  Homogeneous cooling: Haff's law (Haff, J. Fluid Mech. 134 (1983) 401)
# ---------------------------------------------------------------------------------------------


def carnahan_starling_g0(phi):
    """Radial distribution at contact g0 = (1 - phi/2)/(1 - phi)^3 [-] for solid fraction phi
    (Carnahan & Starling, J. Chem. Phys. 51 (1969) 635; VALIDATION.md s.4)."""
    phi = np.asarray(phi, dtype=float)
    return (1.0 - 0.5 * phi) / (1.0 - phi) ** 3


def haff_time_constant(e, phi, d, T0):
    """Haff time tau [s]: 1/tau = (4/sqrt(pi)) (1 - e^2) phi g0(phi) sqrt(T0) / d.

    e [-] restitution, phi [-] solid fraction, d [m] diameter, T0 [m^2/s^2] initial granular
    temperature <|c|^2>/3. Smooth spheres (VALIDATION.md s.4; Haff 1983, Enskog prefactor).
    """
    e = np.asarray(e, dtype=float)
    rate = (4.0 / np.sqrt(np.pi)) * (1.0 - e**2) * phi * carnahan_starling_g0(phi) * np.sqrt(T0) / d
    return 1.0 / rate


def haff_temperature(t, T0, tau):
    """T(t) = T0 / (1 + t/tau)^2 [m^2/s^2] (VALIDATION.md s.4)."""
    return T0 / (1.0 + np.asarray(t, dtype=float) / tau) ** 2


# ---------------------------------------------------------------------------------------------
# s.5  Hopper / silo discharge: Beverloo et al., Chem. Eng. Sci. 15 (1961) 260
# ---------------------------------------------------------------------------------------------


def _beverloo_aperture(opening, d, k):
    aperture = np.asarray(opening, dtype=float) - k * np.asarray(d, dtype=float)
    if np.any(aperture <= 0.0):
        raise ValueError("opening <= k d: Beverloo's law does not apply (the orifice arches)")
    return aperture


def beverloo_circular(rho_b, D0, d, C=0.58, k=1.4, g=9.81):
    """Mass flow rate W = C rho_b sqrt(g) (D0 - k d)^(5/2) [kg/s] through a circular orifice.

    rho_b [kg/m^3] bulk density (~0.6 rho_p), D0 [m] orifice diameter, d [m] grain diameter,
    g [m/s^2] (VALIDATION.md s.5).
    """
    return C * rho_b * np.sqrt(g) * _beverloo_aperture(D0, d, k) ** 2.5


def beverloo_slot(rho_b, W0, L, d, C=1.03, k=1.4, g=9.81):
    """Mass flow rate W = C' rho_b sqrt(g) L (W0 - k d)^(3/2) [kg/s] through a slot of width
    W0 [m] and length L [m] (VALIDATION.md s.5)."""
    return C * rho_b * np.sqrt(g) * L * _beverloo_aperture(W0, d, k) ** 1.5
