"""Per-contact bodies: the geometry of a particle-particle or particle-wall contact, dispatch to
the contact law, and the resulting force, torques and new tangential spring.

Written once, free of allocation and Python objects, so the CPU launchers (``prange`` over
particles) and a future numba-cuda launcher call the same code.
"""

import math

from ..jit import body, contact_body
from ..physics.hertz_mindlin import hertz_mindlin_coefficients
from ..physics.lsd import lsd_coefficients
from ..physics.pair_parameters import (
    MODEL_HERTZ_MINDLIN, P_DAMP, P_E_STAR, P_ETAT_RATIO, P_G_STAR, P_KN, P_KT_RATIO, P_MU,
    P_MU_ROLL,
)
from ..geometry.walls import (COL_DIRECTION, COL_KIND, COL_POINT, COL_R0, COL_RIM_FLAGS,
                              COL_T0, COL_T1, COL_R1, COL_VELOCITY, KIND_REVOLVED)
from ..physics.rolling import rolling_torque
from .records import ANY_LAW
from ..physics.spring_dashpot import contact_force


@body
def law_coefficients(model, params, delta, r_eff, m_eff):
    """(k_n, eta_n, k_t, eta_t) of the pair's law at overlap delta; params is one table row."""
    if model == MODEL_HERTZ_MINDLIN:
        return hertz_mindlin_coefficients(delta, r_eff, m_eff, params[P_E_STAR],
                                          params[P_G_STAR], params[P_DAMP])
    return lsd_coefficients(m_eff, params[P_KN], params[P_DAMP], params[P_KT_RATIO],
                            params[P_ETAT_RATIO])


@body
def elastic_energy(model, k_n, k_t, delta, hx, hy, hz):
    """Energy stored in the normal and tangential springs [J] (Hertz: (2/5) k_n delta^2)."""
    h2 = hx * hx + hy * hy + hz * hz
    if model == MODEL_HERTZ_MINDLIN:
        return 0.4 * k_n * delta * delta + 0.5 * k_t * h2
    return 0.5 * k_n * delta * delta + 0.5 * k_t * h2


@body
def pair_separation(i, j, x, sx, sy, sz):
    """Vector from i to the image of j shifted by (sx, sy, sz) [m], and its squared length.

    The coordinate difference is taken first and the shift added after, so the separation
    seen from j is the exact negative of the one seen from i (a full list or a GPU kernel
    that evaluates both sides agrees bitwise with the half list; ROADMAP.md)."""
    dx = (x[j, 0] - x[i, 0]) + sx
    dy = (x[j, 1] - x[i, 1]) + sy
    dz = (x[j, 2] - x[i, 2]) + sz
    return dx, dy, dz, dx * dx + dy * dy + dz * dz


@body
def particle_pair(i, j, dx, dy, dz, dist2, x, v, omega, radius, mass, params, model,
                  hx, hy, hz, dt, variant=ANY_LAW):
    """Contact of particles i and j (indices into the state arrays).

    ``params`` is the table row for (type_i, type_j); (dx, dy, dz) [m] is the separation from i
    to j's image and dist2 its square (:func:`pair_separation`). ``variant``
    (:mod:`grainflow.kernels.records`): :data:`LINEAR_SLIDING` compiles the body for the
    linear spring-dashpot without rolling resistance (``model`` and the row's mu_roll are then
    not read: the caller guarantees MODEL_LSD and mu_roll = 0 in every row), :data:`ANY_LAW`
    dispatches on ``model`` (the same arithmetic: bitwise the same results). Returns
    (delta, fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, hx', hy', hz', energy):
    force on i (j gets the opposite), torques on i and on j, the new tangential spring and the
    stored elastic energy. delta <= 0 means no contact: forces are 0 and the spring is reset.
    """
    ri = radius[i]
    rj = radius[j]
    reach = ri + rj
    if dist2 >= reach * reach or dist2 == 0.0:
        return (0.0 if dist2 > 0.0 else reach, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.0)
    dist = math.sqrt(dist2)
    delta = reach - dist
    inv = 1.0 / dist
    nx = dx * inv
    ny = dy * inv
    nz = dz * inv
    # velocity of i's contact point relative to j's: v_i - v_j + (R_i w_i + R_j w_j) x n
    wx = ri * omega[i, 0] + rj * omega[j, 0]
    wy = ri * omega[i, 1] + rj * omega[j, 1]
    wz = ri * omega[i, 2] + rj * omega[j, 2]
    vrx = v[i, 0] - v[j, 0] + (wy * nz - wz * ny)
    vry = v[i, 1] - v[j, 1] + (wz * nx - wx * nz)
    vrz = v[i, 2] - v[j, 2] + (wx * ny - wy * nx)
    m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
    # R* = R_i R_j / (R_i + R_j) is written out where it is used (the Hertz branch, the
    # rolling limiter), so a linear law without rolling resistance divides by nothing else
    if variant.ndim == 1:                   # LINEAR_SLIDING, fixed at compile time
        k_n, eta_n, k_t, eta_t = lsd_coefficients(m_eff, params[P_KN], params[P_DAMP],
                                                  params[P_KT_RATIO], params[P_ETAT_RATIO])
    else:
        k_n, eta_n, k_t, eta_t = law_coefficients(model, params, delta, ri * rj / reach,
                                                  m_eff)
    fx, fy, fz, fn_mag, hx, hy, hz = contact_force(delta, nx, ny, nz, vrx, vry, vrz,
                                                   hx, hy, hz, dt, k_n, eta_n, k_t, eta_t,
                                                   params[P_MU])
    ftx = fx - (fx * nx + fy * ny + fz * nz) * nx
    fty = fy - (fx * nx + fy * ny + fz * nz) * ny
    ftz = fz - (fx * nx + fy * ny + fz * nz) * nz
    # torque on i: (R_i n) x F_t; on j: (-R_j n) x (-F_t) = R_j n x F_t
    cx = ny * ftz - nz * fty
    cy = nz * ftx - nx * ftz
    cz = nx * fty - ny * ftx
    if variant.ndim == 1:
        # no rolling torque: the sums below are those of rolling_torque's (0, 0, 0) (adding
        # or subtracting +0.0 changes no value but the sign of a zero, which the load sums
        # starting at +0.0 cannot see)
        energy = 0.5 * k_n * delta * delta + 0.5 * k_t * (hx * hx + hy * hy + hz * hz)
        return (delta, fx, fy, fz, ri * cx, ri * cy, ri * cz, rj * cx, rj * cy, rj * cz,
                hx, hy, hz, energy)
    # rolling limiter inertia: solid spheres, I = (2/5) m R^2 (physics/rolling.py)
    ii = 0.4 * mass[i] * ri * ri
    ij = 0.4 * mass[j] * rj * rj
    rx, ry, rz = rolling_torque(omega[i, 0] - omega[j, 0], omega[i, 1] - omega[j, 1],
                                omega[i, 2] - omega[j, 2], params[P_MU_ROLL], ri * rj / reach,
                                fn_mag, ii * ij / (ii + ij), dt)
    energy = elastic_energy(model, k_n, k_t, delta, hx, hy, hz)
    return (delta, fx, fy, fz, ri * cx + rx, ri * cy + ry, ri * cz + rz,
            rj * cx - rx, rj * cy - ry, rj * cz - rz, hx, hy, hz, energy)


@body
def wall_contact(i, nx, ny, nz, delta, ux, uy, uz, v, omega, radius, mass, params, model,
                 hx, hy, hz, dt):
    """Contact of particle i with a rigid wall surface of any shape, given the contact.

    (nx, ny, nz) is the unit normal from the particle centre towards its closest wall point,
    delta > 0 [m] the overlap (radius minus the distance to that point) and (ux, uy, uz)
    [m/s] the wall's velocity there. The wall acts as a partner of infinite mass and radius:
    m_eff = m_i, R_eff = R_i. Returns (fx, fy, fz, tx, ty, tz, hx', hy', hz', energy) for i.
    """
    ri = radius[i]
    wx = ri * omega[i, 0]
    wy = ri * omega[i, 1]
    wz = ri * omega[i, 2]
    vrx = v[i, 0] - ux + (wy * nz - wz * ny)
    vry = v[i, 1] - uy + (wz * nx - wx * nz)
    vrz = v[i, 2] - uz + (wx * ny - wy * nx)
    m_eff = mass[i]
    k_n, eta_n, k_t, eta_t = law_coefficients(model, params, delta, ri, m_eff)
    fx, fy, fz, fn_mag, hx, hy, hz = contact_force(delta, nx, ny, nz, vrx, vry, vrz,
                                                   hx, hy, hz, dt, k_n, eta_n, k_t, eta_t,
                                                   params[P_MU])
    fdn = fx * nx + fy * ny + fz * nz
    ftx = fx - fdn * nx
    fty = fy - fdn * ny
    ftz = fz - fdn * nz
    rx, ry, rz = rolling_torque(omega[i, 0], omega[i, 1], omega[i, 2], params[P_MU_ROLL],
                                ri, fn_mag, 0.4 * mass[i] * ri * ri, dt)   # I = (2/5) m R^2
    energy = elastic_energy(model, k_n, k_t, delta, hx, hy, hz)
    return (fx, fy, fz,
            ri * (ny * ftz - nz * fty) + rx, ri * (nz * ftx - nx * ftz) + ry,
            ri * (nx * fty - ny * ftx) + rz, hx, hy, hz, energy)


@body
def plane_gap(xi, yi, zi, px, py, pz, nx, ny, nz):
    """Signed distance [m] of the point (xi, yi, zi) from the plane through (px, py, pz) with
    unit normal (nx, ny, nz) pointing into the domain: (x - p) . n. A plane wall's contact
    overlap is r_i minus this (one formula for the contact body and the walls' skip test)."""
    return (xi - px) * nx + (yi - py) * ny + (zi - pz) * nz


@body
def plane_wall_contact(i, x, v, omega, radius, mass, params, model, wall, hx, hy, hz, dt):
    """Contact of particle i with an infinite plane wall.

    ``wall`` = (px, py, pz, nx, ny, nz, ux, uy, uz, ...): a point on the plane [m], its unit
    normal pointing into the domain, and the wall velocity [m/s]. Returns
    (delta, fx, fy, fz, tx, ty, tz, hx', hy', hz', energy) for particle i.
    """
    p = COL_POINT
    d = COL_DIRECTION
    delta = radius[i] - plane_gap(x[i, 0], x[i, 1], x[i, 2], wall[p], wall[p + 1], wall[p + 2],
                                  wall[d], wall[d + 1], wall[d + 2])
    if delta <= 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # contact normal from the particle towards the wall
    fx, fy, fz, tx, ty, tz, hx, hy, hz, energy = wall_contact(
        i, -wall[d], -wall[d + 1], -wall[d + 2], delta, wall[COL_VELOCITY],
        wall[COL_VELOCITY + 1], wall[COL_VELOCITY + 2], v, omega, radius, mass, params, model,
        hx, hy, hz, dt)
    return (delta, fx, fy, fz, tx, ty, tz, hx, hy, hz, energy)


REACH_MARGIN = 1.0e-6
"""Relative margin on the radius in the walls' skip tests: a wall is skipped only when it is
out of reach by more than round-off can account for (the contact body decides the rest)."""


@body
def revolved_out_of_reach(xi, yi, zi, r, wall):
    """True when the sphere of radius r [m] at (xi, yi, zi) cannot touch the surface of
    revolution ``wall``: its centre lies outside the box [min t - r, max t + r] x [min rho -
    r, max rho + r] around the meridional segment (t0, r0) -> (t1, r1), t along the axis and
    rho from it (r grown by ``REACH_MARGIN``). Every point of the segment, rims included, lies
    in that box, so a skipped wall is one :func:`revolved_wall_contact` finds no overlap with.
    """
    reach = r * (1.0 + REACH_MARGIN)
    dx = xi - wall[COL_POINT]
    dy = yi - wall[COL_POINT + 1]
    dz = zi - wall[COL_POINT + 2]
    ux = wall[COL_DIRECTION]
    uy = wall[COL_DIRECTION + 1]
    uz = wall[COL_DIRECTION + 2]
    t = dx * ux + dy * uy + dz * uz
    t0 = wall[COL_T0]
    t1 = wall[COL_T1]
    if t < min(t0, t1) - reach or t > max(t0, t1) + reach:
        return True
    ex = dx - t * ux
    ey = dy - t * uy
    ez = dz - t * uz
    rho2 = ex * ex + ey * ey + ez * ez
    far = max(wall[COL_R0], wall[COL_R1]) + reach
    if rho2 > far * far:
        return True
    near = min(wall[COL_R0], wall[COL_R1]) - reach
    return near > 0.0 and rho2 < near * near


@body
def wall_out_of_reach(xi, yi, zi, r, wall):
    """True when a sphere of radius r [m] at (xi, yi, zi) cannot touch ``wall``, for either
    kind: a plane when its gap (:func:`plane_gap`) is at least r, a surface of revolution by
    :func:`revolved_out_of_reach`. The particle pass skips such walls; the reach masks call
    it with r grown by the travel before the next rebuild."""
    if int(wall[COL_KIND]) == KIND_REVOLVED:
        return revolved_out_of_reach(xi, yi, zi, r, wall)
    return plane_gap(xi, yi, zi, wall[COL_POINT], wall[COL_POINT + 1], wall[COL_POINT + 2],
                     wall[COL_DIRECTION], wall[COL_DIRECTION + 1],
                     wall[COL_DIRECTION + 2]) >= r


@body
def revolved_wall_contact(i, x, v, omega, radius, mass, params, model, wall, hx, hy, hz, dt):
    """Contact of particle i with a surface of revolution (cylinder, cone, disk; see
    :mod:`grainflow.geometry.walls`).

    ``wall`` = (point[3], axis[3], velocity[3], material, kind, t0, r0, t1, r1, rim flags).
    In the particle's meridional plane (t along the axis, rho from it) the closest point of the
    segment (t0, r0) -> (t1, r1) is found; inside the segment the gap is the distance to its
    line (a thin shell, solid from both sides: particles leaving an orifice may pass under a
    plate or outside a funnel), beyond an end the distance to that rim circle when the rim is
    an edge (else no contact).
    Returns (delta, fx, fy, fz, tx, ty, tz, hx', hy', hz', energy) for particle i.
    """
    ri = radius[i]
    dx = x[i, 0] - wall[COL_POINT]
    dy = x[i, 1] - wall[COL_POINT + 1]
    dz = x[i, 2] - wall[COL_POINT + 2]
    ux = wall[COL_DIRECTION]
    uy = wall[COL_DIRECTION + 1]
    uz = wall[COL_DIRECTION + 2]
    t = dx * ux + dy * uy + dz * uz
    ex = dx - t * ux
    ey = dy - t * uy
    ez = dz - t * uz
    rho = math.sqrt(ex * ex + ey * ey + ez * ez)
    if rho > 0.0:
        ex /= rho
        ey /= rho
        ez /= rho
    else:                                   # on the axis: any radial direction
        if abs(ux) < 0.9:
            ex, ey, ez = 0.0, uz, -uy       # u x (1, 0, 0)
        else:
            ex, ey, ez = -uz, 0.0, ux       # u x (0, 1, 0)
        norm = math.sqrt(ex * ex + ey * ey + ez * ez)
        ex /= norm
        ey /= norm
        ez /= norm
    t0 = wall[COL_T0]
    r0 = wall[COL_R0]
    st = wall[COL_T1] - t0
    sr = wall[COL_R1] - r0
    length2 = st * st + sr * sr
    s = ((t - t0) * st + (rho - r0) * sr) / length2
    flags = int(wall[COL_RIM_FLAGS])
    rim = False
    if s < 0.0:
        if (flags & 1) == 0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        s = 0.0
        rim = True
    elif s > 1.0:
        if (flags & 2) == 0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        s = 1.0
        rim = True
    gt = t - (t0 + s * st)                  # from the wall point to the centre, (t, rho)
    gr = rho - (r0 + s * sr)
    if rim:
        dist = math.sqrt(gt * gt + gr * gr)
        delta = ri - dist
        if delta <= 0.0 or dist == 0.0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        nt = -gt / dist
        nr = -gr / dist
    else:
        length = math.sqrt(length2)
        nt = -sr / length                   # minus the inner normal (sr, -st) / length
        nr = st / length
        gap = -(gt * nt + gr * nr)          # signed: > 0 on the inner side
        if gap < 0.0:                       # the other side of the shell: mirror normal
            gap = -gap
            nt = -nt
            nr = -nr
        delta = ri - gap
        if delta <= 0.0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    nx = nt * ux + nr * ex
    ny = nt * uy + nr * ey
    nz = nt * uz + nr * ez
    fx, fy, fz, tx, ty, tz, hx, hy, hz, energy = wall_contact(
        i, nx, ny, nz, delta, wall[COL_VELOCITY], wall[COL_VELOCITY + 1],
        wall[COL_VELOCITY + 2], v, omega, radius, mass, params, model, hx, hy, hz, dt)
    return (delta, fx, fy, fz, tx, ty, tz, hx, hy, hz, energy)


@contact_body
def any_wall_contact(i, x, v, omega, radius, mass, params, model, wall, hx, hy, hz, dt):
    """Dispatch on the wall kind (row column ``COL_KIND``): plane or surface of revolution."""
    if int(wall[COL_KIND]) == KIND_REVOLVED:
        return revolved_wall_contact(i, x, v, omega, radius, mass, params, model, wall,
                                     hx, hy, hz, dt)
    return plane_wall_contact(i, x, v, omega, radius, mass, params, model, wall, hx, hy, hz, dt)
