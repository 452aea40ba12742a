"""Hertz-Mindlin contact coefficients (no-slip Mindlin tangential stiffness, Tsuji-type damping).

With S_n = 2 E* sqrt(R* delta) and S_t = 8 G* sqrt(R* delta):
  elastic normal force  F = (2/3) S_n delta = (4/3) E* sqrt(R*) delta^(3/2)  (Hertz 1882)
  eta_n = -2 sqrt(5/6) beta sqrt(S_n m*),  eta_t = -2 sqrt(5/6) beta sqrt(S_t m*),  k_t = S_t
  beta = ln e / sqrt(ln^2 e + pi^2)
(Tsuji, Tanaka & Ishida 1992; the form used by LIGGGHTS' hertz/history model;
Di Renzo & Di Maio 2004 for G*). VALIDATION.md section 3 gives the elastic two-body solution.
"""

import math

from ..jit import body

SQRT_5_6 = math.sqrt(5.0 / 6.0)


def hertz_damping_factor(restitution: float) -> float:
    """beta(e) = ln e / sqrt(ln^2 e + pi^2) [-] (<= 0; 0 for e = 1)."""
    if restitution >= 1.0:
        return 0.0
    ln_e = math.log(restitution)
    return ln_e / math.sqrt(ln_e ** 2 + math.pi ** 2)


def hertz_collision_time(m_eff: float, r_eff: float, e_star: float, impact_speed: float) -> float:
    """Elastic Hertz contact duration t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) [s] (VALIDATION.md s.3)."""
    return 2.868 * (m_eff ** 2 / (r_eff * e_star ** 2 * impact_speed)) ** 0.2


@body
def hertz_mindlin_coefficients(delta, r_eff, m_eff, e_star, g_star, beta):
    """Return secant (k_n [N/m], eta_n [kg/s], k_t [N/m], eta_t [kg/s]) at overlap delta [m].

    The elastic normal force is k_n delta with k_n = (4/3) E* sqrt(R* delta).
    """
    root = math.sqrt(r_eff * delta)
    s_n = 2.0 * e_star * root
    s_t = 8.0 * g_star * root
    k_n = (2.0 / 3.0) * s_n
    eta_n = -2.0 * SQRT_5_6 * beta * math.sqrt(s_n * m_eff)
    eta_t = -2.0 * SQRT_5_6 * beta * math.sqrt(s_t * m_eff)
    return k_n, eta_n, s_t, eta_t
