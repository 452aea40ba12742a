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
def euler_particle(i, kin, loads, props, dt, out):
    """Symplectic Euler (MFiX; Garg et al. 2012, eq. 2.13) for particle i into ``out``:

        v' = v + (F / m) dt,   x' = x + v' dt,   w' = w + (T / I) dt

    ``kin`` (x [m], v [m/s], omega [rad/s]) is read, ``out`` (same layout) written; dt [s]."""
    inv_m = 1.0 / props[MASS][i]
    inv_i = 1.0 / props[INERTIA][i]
    for a in range(3):
        vn = kin[VEL][i, a] + loads[FORCE][i, a] * inv_m * dt
        out[VEL][i, a] = vn
        out[POS][i, a] = kin[POS][i, a] + vn * dt
        out[SPIN][i, a] = kin[SPIN][i, a] + loads[TORQUE][i, a] * inv_i * dt


@body
def scan_particle(i, x, v, bounds):
    """Post-step checks of particle i: (squared displacement since the neighbour build [m^2],
    inf if x or v is not finite; True if x or v is not finite; True if outside a non-periodic
    extent of the box ``bounds``; True if past or within the margin of a watch plane,
    (x - point) . normal > -margin)."""
    d2 = 0.0
    outside = False
    for a in range(3):
        d = x[i, a] - bounds[XREF][i, a]
        d2 += d * d
        if not bounds[PERIODIC][a] and (x[i, a] < bounds[LO][a] or x[i, a] > bounds[HI][a]):
            outside = True
    bad = not (d2 < np.inf and v[i, 0] - v[i, 0] == 0.0 and v[i, 1] - v[i, 1] == 0.0
               and v[i, 2] - v[i, 2] == 0.0)
    if bad:
        d2 = np.inf
    crossed = False
    planes = bounds[PLANES]
    for k in range(planes.shape[0]):
        s = ((x[i, 0] - planes[k, 3]) * planes[k, 0] + (x[i, 1] - planes[k, 4]) * planes[k, 1]
             + (x[i, 2] - planes[k, 5]) * planes[k, 2])
        if s > -planes[k, 6]:
            crossed = True
    return d2, bad, outside, crossed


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
