"""Predicted contact onsets in free flight: when a gap that is open now first closes.

In free flight every particle moves with the same constant acceleration g (gravity is the only
force on a particle that touches nothing, unless a fluid acts), so

- a pair's separation changes linearly: d(t) = d + u t, u = v_j - v_i (g cancels), and the pair
  touches when |d(t)|^2 = (R_i + R_j)^2;
- a particle's gap to a static plane wall is a quadratic: G(t) = G + (v . n) t + (g . n) t^2 / 2,
  G = (x - p) . n - R.

Both are the first positive root of c0 + c1 t + c2 t^2 = 0 with c0 > 0 (the gap is open now):
:func:`first_root`, in the cancellation-free form of the quadratic formula (Press et al.,
*Numerical Recipes*, 3rd ed., section 5.6). The free-flight schemes (issue 14;
:mod:`grainflow.integrators.free_flight`, the adaptive scheme's free-flight limit) use the
earliest such time over the neighbour list and the walls within reach as the longest step that
cannot miss a contact's start.
"""

import math

import numpy as np

from ..geometry.walls import COL_DIRECTION, COL_KIND, COL_POINT, COL_VELOCITY, KIND_REVOLVED
from ..jit import body


@body
def first_root(c0, c1, c2):
    """Smallest t > 0 [s] with c0 + c1 t + c2 t^2 = 0, given c0 > 0; inf if there is none.

    With q = -(c1 + sign(c1) sqrt(c1^2 - 4 c0 c2)) / 2 the roots are q / c2 and c0 / q (no
    subtraction of nearly equal numbers)."""
    if c2 == 0.0:
        if c1 < 0.0:
            return -c0 / c1
        return np.inf
    disc = c1 * c1 - 4.0 * c0 * c2
    if disc < 0.0:
        return np.inf
    sq = math.sqrt(disc)
    q = -0.5 * (c1 + sq) if c1 >= 0.0 else -0.5 * (c1 - sq)
    best = np.inf
    if q != 0.0:
        r = c0 / q
        if r > 0.0:
            best = r
    r = q / c2
    if r > 0.0 and r < best:
        best = r
    return best


@body
def pair_onset(dx, dy, dz, dist2, reach, ux, uy, uz):
    """Time [s] until a pair at separation (dx, dy, dz) [m] (squared length dist2 [m^2])
    moving apart at relative velocity (ux, uy, uz) [m/s] (v_j - v_i) first touches, at
    distance ``reach`` [m] (R_i + R_j); 0 if it touches now, inf if it never will in free
    flight: the first root of |d + u t|^2 - reach^2."""
    c0 = dist2 - reach * reach
    if c0 <= 0.0:
        return 0.0
    c1 = 2.0 * (dx * ux + dy * uy + dz * uz)
    if c1 >= 0.0:
        # moving apart (or sideways) with c2 = |u|^2 >= 0: the distance only grows; the
        # same inf first_root gives, without its square root and divisions
        return np.inf
    return first_root(c0, c1, ux * ux + uy * uy + uz * uz)


@body
def wall_onset(xi, yi, zi, vx, vy, vz, r, gx, gy, gz, wall):
    """Time [s] until a particle at (xi, yi, zi) [m] with velocity (vx, vy, vz) [m/s] and
    radius r [m], accelerated by (gx, gy, gz) [m/s^2], first touches ``wall`` (a row of
    :mod:`grainflow.geometry.walls`; a plane moving at its constant velocity); 0 if it
    touches now. A surface of revolution gives 0 (no closed form is used for it: the
    conservative answer, which forbids a long step near such a wall)."""
    if int(wall[COL_KIND]) == KIND_REVOLVED:
        return 0.0
    nx = wall[COL_DIRECTION]
    ny = wall[COL_DIRECTION + 1]
    nz = wall[COL_DIRECTION + 2]
    gap = ((xi - wall[COL_POINT]) * nx + (yi - wall[COL_POINT + 1]) * ny
           + (zi - wall[COL_POINT + 2]) * nz) - r
    if gap <= 0.0:
        return 0.0
    rate = ((vx - wall[COL_VELOCITY]) * nx + (vy - wall[COL_VELOCITY + 1]) * ny
            + (vz - wall[COL_VELOCITY + 2]) * nz)
    return first_root(gap, rate, 0.5 * (gx * nx + gy * ny + gz * nz))


@body
def skin_time(budget, vmax, gmag):
    """Longest time [s] in which a particle at speed <= vmax [m/s] accelerated by |g| = gmag
    [m/s^2] moves less than ``budget`` [m]: the positive root of
    budget - vmax t - gmag t^2 / 2 = 0 (0 if budget <= 0; inf if nothing moves), in the
    cancellation-free form t = 2 budget / (vmax + sqrt(vmax^2 + 2 gmag budget))."""
    if budget <= 0.0:
        return 0.0
    if gmag == 0.0:
        if vmax > 0.0:
            return budget / vmax
        return np.inf
    return 2.0 * budget / (vmax + math.sqrt(vmax * vmax + 2.0 * gmag * budget))
