"""Gas-particle drag laws for CFD-DEM (issue 13; ../shared/VALIDATION.md section 7).

Each law returns the drag-only coefficient of one particle, beta/phi [kg/(m^3 s)], so that
the drag force on it is F_d = (beta/phi) V_p (u_g - v_p) [N] (V_p its volume [m^3]; the
pressure-gradient force -V_p grad p is a separate term), from the gas fraction eps [-], gas
density rho [kg/m^3] and viscosity mu [Pa s], particle diameter d [m] and slip speed
|u_g - v_p| [m/s]. Re = eps rho d |u_g - v_p| / mu (superficial particle Reynolds number).
Written with C_D Re instead of C_D so that a zero slip gives the Stokes-limit coefficient,
not 0 / 0. Every law tends to Stokes drag, beta/phi = 18 mu / d^2 (F_d = 3 pi mu d (u - v)),
for a lone sphere (eps -> 1) at Re -> 0.

- Schiller-Naumann (1933), the isolated sphere: C_D Re = 24 (1 + 0.15 Re^0.687) for
  Re <= 1000, else 0.44 Re; beta/phi = (3/4) C_D Re mu / d^2 (Wen-Yu without its crowding
  factor).
- Wen & Yu (1966): the same times eps^-2.65 (beta/phi = (3/4) C_D rho eps |du| eps^-2.65 / d).
- Gidaspow (1994) as MFIX-Exa blends it: Ergun, 150 phi mu / (eps d^2) + 1.75 rho |du| / d,
  and Wen-Yu, weighted by psi = atan(262.5 (eps - 0.8)) / pi + 1/2 (psi = 1/2 at eps = 0.8).
- Beetstra, van der Hoef & Kuipers (2007, "BVK"): F = 10 phi / eps^2 + eps^2 (1 + 1.5
  sqrt(phi)) + 0.413 Re / (24 eps^2) (1/eps + 3 eps phi + 8.4 Re^-0.343) / (1 + 10^(3 phi)
  Re^(-(1 + 4 phi)/2)); beta/phi = 18 mu eps F / d^2 (already drag-only).
- Tenneti, Garg & Subramaniam (2011, "TGS"), fitted for 0.1 <= phi <= 0.5, 0.01 <= Re <= 300:
  F = (1 + 0.15 Re^0.687) / eps^3 + 5.81 phi / eps^3 + 0.48 phi^(1/3) / eps^4
  + phi^3 Re (0.95 + 0.61 phi^3 / eps^2) is the total fluid force over 3 pi mu d eps |du|, so
  its drag-only part is eps F: beta/phi = 18 mu eps^2 F / d^2.

The laws are pure scalar bodies (:func:`grainflow.jit.body`), for the fluid force term and a
later GPU backend alike; :data:`DRAG_LAWS` names them for the case file.
"""

import math

from ..jit import body

DRAG_SCHILLER_NAUMANN, DRAG_WEN_YU, DRAG_GIDASPOW, DRAG_BVK, DRAG_TGS = range(5)
DRAG_LAWS = {"schiller-naumann": DRAG_SCHILLER_NAUMANN, "wen-yu": DRAG_WEN_YU,
             "gidaspow": DRAG_GIDASPOW, "bvk": DRAG_BVK, "tgs": DRAG_TGS}
"""Case-file name -> law id of :func:`drag_coefficient`."""

WEN_YU_EXPONENT = 2.65
GIDASPOW_BLEND = 262.5      # 150 x 1.75, MFIX-Exa's blending slope
GIDASPOW_SWITCH = 0.8       # gas fraction of the Ergun / Wen-Yu switch


@body
def reynolds(eps, rho, mu, d, slip):
    """Re = eps rho d |u_g - v_p| / mu [-]."""
    return eps * rho * d * slip / mu


@body
def cd_re_sphere(re):
    """C_D Re of an isolated sphere (Schiller & Naumann 1933): 24 (1 + 0.15 Re^0.687) up to
    Re = 1000, 0.44 Re above (the two meet within 0.4 % there)."""
    if re <= 1000.0:
        return 24.0 * (1.0 + 0.15 * re ** 0.687)
    return 0.44 * re


@body
def schiller_naumann(eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)] of an isolated sphere: (3/4) C_D Re mu / d^2."""
    return 0.75 * cd_re_sphere(reynolds(eps, rho, mu, d, slip)) * mu / (d * d)


@body
def wen_yu(eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)] of Wen & Yu (1966): Schiller-Naumann times eps^-2.65."""
    return schiller_naumann(eps, rho, mu, d, slip) * eps ** (-WEN_YU_EXPONENT)


@body
def ergun(eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)] of Ergun's dense-bed law (Gidaspow's eps <= 0.8 branch):
    150 phi mu / (eps d^2) + 1.75 rho |du| / d."""
    phi = 1.0 - eps
    return 150.0 * phi * mu / (eps * d * d) + 1.75 * rho * slip / d


@body
def gidaspow(eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)]: Ergun and Wen-Yu blended by psi = atan(262.5 (eps - 0.8)) / pi
    + 1/2 (MFIX-Exa's smooth form of Gidaspow's switch at eps = 0.8)."""
    psi = math.atan(GIDASPOW_BLEND * (eps - GIDASPOW_SWITCH)) / math.pi + 0.5
    return (1.0 - psi) * ergun(eps, rho, mu, d, slip) + psi * wen_yu(eps, rho, mu, d, slip)


@body
def bvk(eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)] of Beetstra, van der Hoef & Kuipers (2007): 18 mu eps F / d^2
    with F of the module docstring (its inertial term is 0 at Re = 0)."""
    phi = 1.0 - eps
    f = 10.0 * phi / (eps * eps) + eps * eps * (1.0 + 1.5 * math.sqrt(phi))
    re = reynolds(eps, rho, mu, d, slip)
    if re > 0.0:
        f += (0.413 * re / (24.0 * eps * eps) * (1.0 / eps + 3.0 * eps * phi + 8.4 * re ** -0.343)
              / (1.0 + 10.0 ** (3.0 * phi) * re ** (-0.5 * (1.0 + 4.0 * phi))))
    return 18.0 * mu * eps * f / (d * d)


@body
def tgs(eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)] of Tenneti, Garg & Subramaniam (2011), drag only: 18 mu eps^2 F
    / d^2 with F (the total force's) of the module docstring."""
    phi = 1.0 - eps
    re = reynolds(eps, rho, mu, d, slip)
    e3 = eps * eps * eps
    phi3 = phi * phi * phi
    f = ((1.0 + 0.15 * re ** 0.687) / e3 + 5.81 * phi / e3 + 0.48 * phi ** (1.0 / 3.0) / (e3 * eps)
         + phi3 * re * (0.95 + 0.61 * phi3 / (eps * eps)))
    return 18.0 * mu * eps * eps * f / (d * d)


@body
def drag_coefficient(law, eps, rho, mu, d, slip):
    """beta/phi [kg/(m^3 s)] of law id ``law`` (:data:`DRAG_LAWS`)."""
    if law == DRAG_WEN_YU:
        return wen_yu(eps, rho, mu, d, slip)
    if law == DRAG_GIDASPOW:
        return gidaspow(eps, rho, mu, d, slip)
    if law == DRAG_BVK:
        return bvk(eps, rho, mu, d, slip)
    if law == DRAG_TGS:
        return tgs(eps, rho, mu, d, slip)
    return schiller_naumann(eps, rho, mu, d, slip)
