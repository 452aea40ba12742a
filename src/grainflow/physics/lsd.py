"""Linear spring-dashpot (LSD) contact coefficients.

F_n = -(k_n delta + eta_n d(delta)/dt) n,  F_t = -(k_t xi + eta_t v_t)  (capped by Coulomb).
eta_n = alpha sqrt(m_eff k_n) with alpha = 2 |ln e| / sqrt(pi^2 + ln^2 e), which gives the
restitution e exactly for the undamped-clipping two-body problem (MFiX, Garg et al. 2012,
"Documentation of open-source MFIX-DEM software", eq. 2.10; VALIDATION.md section 1).
"""

import math

from ..jit import body


def lsd_damping_factor(restitution: float) -> float:
    """alpha(e) = 2 |ln e| / sqrt(pi^2 + ln^2 e) [-], so that eta_n = alpha sqrt(m_eff k_n) [kg/s]."""
    if restitution >= 1.0:
        return 0.0
    ln_e = math.log(restitution)
    return 2.0 * abs(ln_e) / math.sqrt(math.pi ** 2 + ln_e ** 2)


def lsd_collision_time(k_n: float, m_eff: float, restitution: float) -> float:
    """t_c = pi / sqrt(k_n/m_eff - (eta_n / (2 m_eff))^2) [s] (VALIDATION.md section 1)."""
    eta_n = lsd_damping_factor(restitution) * math.sqrt(m_eff * k_n)
    gamma = eta_n / (2.0 * m_eff)
    return math.pi / math.sqrt(k_n / m_eff - gamma * gamma)


@body
def lsd_coefficients(m_eff, k_n, alpha, kt_ratio, etat_ratio):
    """Return (k_n [N/m], eta_n [kg/s], k_t [N/m], eta_t [kg/s]) for a pair of effective mass m_eff [kg]."""
    eta_n = alpha * math.sqrt(m_eff * k_n)
    return k_n, eta_n, kt_ratio * k_n, etat_ratio * eta_n
