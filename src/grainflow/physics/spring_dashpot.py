"""Normal and tangential spring-dashpot force with a Coulomb-capped tangential spring.

Shared by all laws: a law supplies (k_n, eta_n, k_t, eta_t); this function applies them.
Geometry: n is the unit normal from particle i towards its partner, delta > 0 the overlap,
(vr) the velocity of i's contact point relative to the partner's. The tangential spring xi
(history, i's perspective) is first projected onto the current tangent plane, then advanced:
  xi <- xi - (xi.n) n + v_t dt,   F_t = -k_t xi - eta_t v_t
and if |F_t| > mu |F_n| the force is scaled to the cap and the spring reset consistently,
xi = -(F_t + eta_t v_t) / k_t (Cundall & Strack 1979; LAMMPS gran/hooke/history; MFiX
calc_force_dem). The tensile part of the damped normal force is not clipped (MFiX's model).
"""

import math

from ..jit import body


@body
def contact_force(delta, nx, ny, nz, vrx, vry, vrz, hx, hy, hz, dt,
                  k_n, eta_n, k_t, eta_t, mu):
    """Force on i [N] and new tangential spring [m].

    Returns (fx, fy, fz, fn_mag, hx', hy', hz') where fn_mag = |F_n| [N].
    """
    vn = vrx * nx + vry * ny + vrz * nz
    vtx = vrx - vn * nx
    vty = vry - vn * ny
    vtz = vrz - vn * nz
    fn = -(k_n * delta + eta_n * vn)          # signed component along n (negative pushes i away)
    # tangential spring: rotate into the current tangent plane, then advance
    hn = hx * nx + hy * ny + hz * nz
    hx = hx - hn * nx + vtx * dt
    hy = hy - hn * ny + vty * dt
    hz = hz - hn * nz + vtz * dt
    ftx = -k_t * hx - eta_t * vtx
    fty = -k_t * hy - eta_t * vty
    ftz = -k_t * hz - eta_t * vtz
    ft_mag = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    fn_mag = abs(fn)
    cap = mu * fn_mag
    if ft_mag > cap:
        if ft_mag > 0.0:
            scale = cap / ft_mag
        else:
            scale = 0.0
        ftx *= scale
        fty *= scale
        ftz *= scale
        if k_t > 0.0:
            hx = -(ftx + eta_t * vtx) / k_t
            hy = -(fty + eta_t * vty) / k_t
            hz = -(ftz + eta_t * vtz) / k_t
    return (fn * nx + ftx, fn * ny + fty, fn * nz + ftz, fn_mag, hx, hy, hz)
