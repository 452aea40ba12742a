"""Per-particle update bodies of the integrators, written once for every backend.

Each body advances or checks one particle i and writes into arrays it is given; the schemes
(:mod:`grainflow.integrators`) decide which bodies a step uses, the backends launch them inside
their fused particle passes. Records are those of :mod:`grainflow.backends.records`.
"""

import math

import numpy as np

from ..jit import body
from .records import (FORCE, HI, INERTIA, LO, MASS, PERIODIC, PLANES, POS, RADIUS, SPIN, TORQUE,
                      VEL, XREF)


@body
def write_loads(i, loads, fx, fy, fz, tx, ty, tz):
    """Store particle i's force (fx, fy, fz [N]) and torque (tx, ty, tz [N m]) in ``loads``."""
    force = loads[FORCE]
    torque = loads[TORQUE]
    force[i, 0] = fx
    force[i, 1] = fy
    force[i, 2] = fz
    torque[i, 0] = tx
    torque[i, 1] = ty
    torque[i, 2] = tz


@body
def euler_update(i, fx, fy, fz, tx, ty, tz, kin, props, dt, out):
    """Symplectic Euler (MFiX; Garg et al. 2012, eq. 2.13) for particle i into ``out`` from
    the loads in registers (fx, fy, fz [N], tx, ty, tz [N m]):

        v' = v + (F / m) dt,   x' = x + v' dt,   w' = w + (T / I) dt

    ``kin`` (x [m], v [m/s], omega [rad/s]) is read, ``out`` (same layout) written; dt [s].
    Returns (x', v') (six values) for :func:`scan_values`, so the fused pass scans the new
    state without reading it back."""
    inv_m = 1.0 / props[MASS][i]
    inv_i = 1.0 / props[INERTIA][i]
    x = kin[POS]
    v = kin[VEL]
    w = kin[SPIN]
    vx = v[i, 0] + fx * inv_m * dt
    vy = v[i, 1] + fy * inv_m * dt
    vz = v[i, 2] + fz * inv_m * dt
    px = x[i, 0] + vx * dt
    py = x[i, 1] + vy * dt
    pz = x[i, 2] + vz * dt
    wx = w[i, 0] + tx * inv_i * dt
    wy = w[i, 1] + ty * inv_i * dt
    wz = w[i, 2] + tz * inv_i * dt
    out[VEL][i, 0] = vx
    out[VEL][i, 1] = vy
    out[VEL][i, 2] = vz
    out[POS][i, 0] = px
    out[POS][i, 1] = py
    out[POS][i, 2] = pz
    out[SPIN][i, 0] = wx
    out[SPIN][i, 1] = wy
    out[SPIN][i, 2] = wz
    return px, py, pz, vx, vy, vz


@body
def write_flight(i, px, py, pz, vx, vy, vz, kin, out):
    """Store a free flight's end of particle i in ``out``: position (px, py, pz) [m],
    velocity (vx, vy, vz) [m/s], and its spin unchanged from ``kin`` (no torque acts)."""
    w = kin[SPIN]
    out[POS][i, 0] = px
    out[POS][i, 1] = py
    out[POS][i, 2] = pz
    out[VEL][i, 0] = vx
    out[VEL][i, 1] = vy
    out[VEL][i, 2] = vz
    out[SPIN][i, 0] = w[i, 0]
    out[SPIN][i, 1] = w[i, 1]
    out[SPIN][i, 2] = w[i, 2]


@body
def ballistic_update(i, gx, gy, gz, kin, dt, out):
    """The exact free flight of particle i over dt [s] under the constant acceleration
    (gx, gy, gz) [m/s^2], into ``out``:

        x' = x + v dt + g dt^2 / 2,   v' = v + g dt,   w' = w

    (exact for a particle that touches nothing and feels gravity alone). Returns (x', v')
    (six values) for :func:`scan_values`."""
    x = kin[POS]
    v = kin[VEL]
    h = 0.5 * dt * dt
    px = x[i, 0] + v[i, 0] * dt + gx * h
    py = x[i, 1] + v[i, 1] * dt + gy * h
    pz = x[i, 2] + v[i, 2] * dt + gz * h
    vx = v[i, 0] + gx * dt
    vy = v[i, 1] + gy * dt
    vz = v[i, 2] + gz * dt
    write_flight(i, px, py, pz, vx, vy, vz, kin, out)
    return px, py, pz, vx, vy, vz


@body
def relaxation_weights(k, dt):
    """(phi1 [s], phi2 [s^2]) of a velocity relaxing at the rate k [1/s] over dt [s]:

        phi1 = (1 - exp(-k dt)) / k,   phi2 = (dt - phi1) / k

    (dt and dt^2 / 2 at k = 0), so that dv/dt = a0 - k (v - v0) from v0 gives
    v(dt) = v0 + a0 phi1 and x(dt) = x0 + v0 dt + a0 phi2. For k dt < 1/2 from their
    series, phi1 = dt sum (-k dt)^n / (n + 1)!, phi2 = dt^2 sum (-k dt)^n / (n + 2)!
    (18 terms: the truncation is below 1e-20 relative), where the closed forms would
    subtract nearly equal numbers."""
    z = k * dt
    if z < 0.5:
        s1 = 0.0
        s2 = 0.0
        term = 1.0                       # (-z)^n / n!
        for n in range(18):
            s1 += term / (n + 1)
            s2 += term / ((n + 1) * (n + 2))
            term *= -z / (n + 1)
        return dt * s1, dt * dt * s2
    p1 = -math.expm1(-z) / k
    return p1, (dt - p1) / k


@body
def relaxed_flight_update(i, ax, ay, az, k, kin, dt, out):
    """The exact free flight of particle i over dt [s] under a force linear in its velocity,
    F / m = g + (C - B v) / m, frozen over the step (the fluid force of CFD-DEM,
    :mod:`grainflow.forces.fluid`), into ``out``: with a0 = (ax, ay, az) [m/s^2] the
    acceleration at the start and k = B / m [1/s],

        v' = v + a0 phi1(k, dt),   x' = x + v dt + a0 phi2(k, dt),   w' = w

    (:func:`relaxation_weights`; at k = 0 this is :func:`ballistic_update`'s flight).
    ``out`` may be ``kin`` (each particle's values are read before they are written).
    Returns (x', v') (six values) for :func:`scan_values`."""
    x = kin[POS]
    v = kin[VEL]
    p1, p2 = relaxation_weights(k, dt)
    px = x[i, 0] + v[i, 0] * dt + ax * p2
    py = x[i, 1] + v[i, 1] * dt + ay * p2
    pz = x[i, 2] + v[i, 2] * dt + az * p2
    vx = v[i, 0] + ax * p1
    vy = v[i, 1] + ay * p1
    vz = v[i, 2] + az * p1
    write_flight(i, px, py, pz, vx, vy, vz, kin, out)
    return px, py, pz, vx, vy, vz


@body
def euler_particle(i, kin, loads, props, dt, out):
    """:func:`euler_update` of particle i with its loads read from ``loads``."""
    f = loads[FORCE]
    t = loads[TORQUE]
    euler_update(i, f[i, 0], f[i, 1], f[i, 2], t[i, 0], t[i, 1], t[i, 2], kin, props, dt, out)


@body
def scan_values(i, px, py, pz, vx, vy, vz, bounds):
    """Post-step checks of particle i at position (px, py, pz) [m] and velocity (vx, vy, vz)
    [m/s]: (squared displacement since the neighbour build [m^2], inf if x or v is not
    finite; True if x or v is not finite; True if outside a non-periodic extent of the box
    ``bounds``; True if past or within the margin of a watch plane,
    (x - point) . normal > -margin)."""
    xr = bounds[XREF]
    d = px - xr[i, 0]
    d2 = d * d
    d = py - xr[i, 1]
    d2 += d * d
    d = pz - xr[i, 2]
    d2 += d * d
    lo = bounds[LO]
    hi = bounds[HI]
    periodic = bounds[PERIODIC]
    outside = ((not periodic[0] and (px < lo[0] or px > hi[0]))
               or (not periodic[1] and (py < lo[1] or py > hi[1]))
               or (not periodic[2] and (pz < lo[2] or pz > hi[2])))
    bad = not (d2 < np.inf and vx - vx == 0.0 and vy - vy == 0.0 and vz - vz == 0.0)
    if bad:
        d2 = np.inf
    crossed = False
    planes = bounds[PLANES]
    for k in range(planes.shape[0]):
        s = ((px - planes[k, 3]) * planes[k, 0] + (py - planes[k, 4]) * planes[k, 1]
             + (pz - planes[k, 5]) * planes[k, 2])
        if s > -planes[k, 6]:
            crossed = True
    return d2, bad, outside, crossed


@body
def scan_particle(i, x, v, bounds):
    """:func:`scan_values` of particle i at ``x[i]`` [m], ``v[i]`` [m/s]."""
    return scan_values(i, x[i, 0], x[i, 1], x[i, 2], v[i, 0], v[i, 1], v[i, 2], bounds)


@body
def heun_predict_particle(i, kin, loads, props, dt, out):
    """Euler predictor of the embedded pair for particle i into ``out``:
    v* = v + (F/m) dt, x* = x + v* dt, w* = w + (T/I) dt (the same as :func:`euler_particle`)."""
    euler_particle(i, kin, loads, props, dt, out)


@body
def heun_correct_particle(i, kin, loads, trial_loads, props, dt, trial, out):
    """Trapezoidal (Heun) corrector for particle i; returns (error [m/s], |v'|^2 [m^2/s^2]).

    v' = v + (F + F*) dt / (2 m), x' = x + (v + v') dt / 2, w' = w + (T + T*) dt / (2 I);
    error = max(|v' - v*|, R |w' - w*|), with (F*, T*) = ``trial_loads`` evaluated at the
    predicted state ``trial`` (Hairer, Norsett & Wanner, Solving ODEs I, II.1 and II.4)."""
    h = 0.5 * dt
    inv_m = 1.0 / props[MASS][i]
    inv_i = 1.0 / props[INERTIA][i]
    dv2 = 0.0
    dw2 = 0.0
    v2 = 0.0
    for a in range(3):
        vn = kin[VEL][i, a] + (loads[FORCE][i, a] + trial_loads[FORCE][i, a]) * inv_m * h
        wn = kin[SPIN][i, a] + (loads[TORQUE][i, a] + trial_loads[TORQUE][i, a]) * inv_i * h
        out[VEL][i, a] = vn
        out[POS][i, a] = kin[POS][i, a] + (kin[VEL][i, a] + vn) * h
        out[SPIN][i, a] = wn
        d = vn - trial[VEL][i, a]
        dv2 += d * d
        d = wn - trial[SPIN][i, a]
        dw2 += d * d
        v2 += vn * vn
    r = props[RADIUS][i]
    err = math.sqrt(max(dv2, r * r * dw2))
    return err, v2
