"""Symplectic (semi-implicit) Euler, the MFiX DEM default (Garg et al. 2012, eq. 2.13):

    v^{n+1} = v^n + (F^n / m) dt,    x^{n+1} = x^n + v^{n+1} dt,
    w^{n+1} = w^n + (T^n / I) dt

with F^n including gravity (m g). First order globally; its error on a collision is measured
in tests/validation/test_binary_lsd.py.
"""

import numpy as np
from numba import prange

from ..jit import body, cpu_launcher
from ..kernels.cpu_forces import STAT_ENERGY, STAT_MAX_OVERLAP, STAT_WALL_CONTACTS
from ..kernels.particle_body import store_total_force


@body
def euler_particle(i, x, v, omega, force, torque, mass, inertia, dt):
    """Advance particle i by one symplectic Euler step of dt [s], in place."""
    inv_m = 1.0 / mass[i]
    inv_i = 1.0 / inertia[i]
    for a in range(3):
        v[i, a] += force[i, a] * inv_m * dt
        x[i, a] += v[i, a] * dt
        omega[i, a] += torque[i, a] * inv_i * dt


@body
def scan_particle(i, x, v, x_ref, box_lo, box_hi, periodic):
    """Post-step checks of particle i: (squared displacement since the neighbour build [m^2],
    inf if x or v is not finite; True if x or v is not finite; True if outside a non-periodic
    extent of the box)."""
    d2 = 0.0
    outside = False
    for a in range(3):
        d = x[i, a] - x_ref[i, a]
        d2 += d * d
        if not periodic[a] and (x[i, a] < box_lo[a] or x[i, a] > box_hi[a]):
            outside = True
    bad = not (d2 < np.inf and v[i, 0] - v[i, 0] == 0.0 and v[i, 1] - v[i, 1] == 0.0
               and v[i, 2] - v[i, 2] == 0.0)
    if bad:
        d2 = np.inf
    return d2, bad, outside


@cpu_launcher
def forces_euler_and_scan(n, nchunks, x, v, omega, radius, mass, inertia, ptype, wall_table,
                          model, walls, wall_hist_in, wall_hist_out, gravity, dt, pair_buffer,
                          force, torque, stats, x_ref, box_lo, box_hi, periodic):
    """The particle pass of the force evaluation (:func:`total_force` into ``force`` /
    ``torque``, wall statistics into ``stats``) fused with :func:`euler_particle` and the
    post-step scan (:func:`scan_particle`), in one parallel region: each particle's total force
    depends only on the finished pair pass and on the particle itself.

    Returns an (nchunks, 3) array per chunk: the largest squared displacement since the
    neighbour build [m^2] (inf if non-finite), the first index with a non-finite position or
    velocity, and the first index outside a non-periodic extent of the domain (-1: none)."""
    out = np.zeros((nchunks, 3))
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        wall_contacts = 0
        max_ratio = 0.0
        energy = 0.0
        worst = 0.0
        first_bad = -1
        first_out = -1
        for i in range(c * step, min(n, (c + 1) * step)):
            nw, ratio, e = store_total_force(i, x, v, omega, radius, mass, ptype, wall_table,
                                             model, walls, wall_hist_in, wall_hist_out,
                                             gravity, dt, pair_buffer, force, torque)
            wall_contacts += nw
            if ratio > max_ratio:
                max_ratio = ratio
            energy += e
            euler_particle(i, x, v, omega, force, torque, mass, inertia, dt)
            d2, bad, outside = scan_particle(i, x, v, x_ref, box_lo, box_hi, periodic)
            if bad and first_bad < 0:
                first_bad = i
            if outside and first_out < 0:
                first_out = i
            if d2 > worst:
                worst = d2
        stats[c, STAT_WALL_CONTACTS] = wall_contacts
        if max_ratio > stats[c, STAT_MAX_OVERLAP]:
            stats[c, STAT_MAX_OVERLAP] = max_ratio
        stats[c, STAT_ENERGY] += energy
        out[c, 0] = worst
        out[c, 1] = first_bad
        out[c, 2] = first_out
    return out
