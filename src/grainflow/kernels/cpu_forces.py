"""CPU launchers for the force evaluation: pair contacts over the half list, then a per-particle
pass that sums the per-thread buffers, adds walls and gravity.

Parallel layout: the half list is cut into ``nchunks`` ranges of owner indices with similar pair
counts; chunk c accumulates into its own buffer ``pair_buffer[c]`` (race-free, deterministic for
a given thread count), and the particle pass sums the buffers in chunk order.
"""

import numpy as np
from numba import prange

from ..jit import cpu_launcher
from .pair_body import pair_separation, particle_pair
from .particle_body import store_total_force

STAT_CONTACTS = 0
STAT_MAX_OVERLAP = 1
STAT_ENERGY = 2
STAT_WALL_CONTACTS = 3
N_STATS = 4
MAX_OVERLAP_RATIO = 0.5
"""Overlap / diameter above which a state is unphysical (the run stops with an error)."""


@cpu_launcher
def pair_forces(chunk_bounds, x, v, omega, radius, mass, ptype, table, model, shifts,
                partners, images, count, hist_in, hist_out, dt, pair_buffer, stats):
    """Contact forces of all listed pairs into ``pair_buffer[c, i, 0:6]`` (force, torque).

    Writes the new springs to ``hist_out`` (``hist_in`` is not modified) and per-chunk
    statistics (contacts, max overlap / diameter, elastic energy [J]) to ``stats[c]``.
    """
    nchunks = chunk_bounds.shape[0] - 1
    for c in prange(nchunks):
        buf = pair_buffer[c]
        buf[:, :] = 0.0
        contacts = 0
        max_ratio = 0.0
        energy = 0.0
        for i in range(chunk_bounds[c], chunk_bounds[c + 1]):
            ti = ptype[i]
            for k in range(count[i]):
                j = partners[i, k]
                code = images[i, k]
                dx, dy, dz, dist2 = pair_separation(i, j, x, shifts[code, 0], shifts[code, 1],
                                                    shifts[code, 2])
                reach = radius[i] + radius[j]
                if dist2 >= reach * reach:       # not touching: the spring resets
                    hist_out[i, k, 0] = 0.0
                    hist_out[i, k, 1] = 0.0
                    hist_out[i, k, 2] = 0.0
                    continue
                (delta, fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, hx, hy, hz,
                 e) = particle_pair(i, j, dx, dy, dz, dist2, x, v, omega, radius, mass,
                                    table[ti, ptype[j]], model, hist_in[i, k, 0],
                                    hist_in[i, k, 1], hist_in[i, k, 2], dt)
                hist_out[i, k, 0] = hx
                hist_out[i, k, 1] = hy
                hist_out[i, k, 2] = hz
                if delta > 0.0:
                    buf[i, 0] += fx
                    buf[i, 1] += fy
                    buf[i, 2] += fz
                    buf[i, 3] += tix
                    buf[i, 4] += tiy
                    buf[i, 5] += tiz
                    buf[j, 0] -= fx
                    buf[j, 1] -= fy
                    buf[j, 2] -= fz
                    buf[j, 3] += tjx
                    buf[j, 4] += tjy
                    buf[j, 5] += tjz
                    contacts += 1
                    ratio = delta / (2.0 * min(radius[i], radius[j]))
                    if ratio > max_ratio:
                        max_ratio = ratio
                    energy += e
        stats[c, STAT_CONTACTS] = contacts
        stats[c, STAT_MAX_OVERLAP] = max_ratio
        stats[c, STAT_ENERGY] = energy
        stats[c, STAT_WALL_CONTACTS] = 0.0


@cpu_launcher
def particle_forces(n, nchunks, x, v, omega, radius, mass, ptype, wall_table, model, walls,
                    wall_hist_in, wall_hist_out, gravity, dt, pair_buffer, force, torque,
                    stats):
    """Total force and torque per particle (:func:`particle_body.total_force`): sum of pair
    buffers + plane walls + m g. Adds wall contacts, overlaps and energies to ``stats[c]``."""
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        wall_contacts = 0
        max_ratio = 0.0
        energy = 0.0
        for i in range(c * step, min(n, (c + 1) * step)):
            nw, ratio, e = store_total_force(i, x, v, omega, radius, mass, ptype, wall_table,
                                             model, walls, wall_hist_in, wall_hist_out,
                                             gravity, dt, pair_buffer, force, torque)
            wall_contacts += nw
            if ratio > max_ratio:
                max_ratio = ratio
            energy += e
        stats[c, STAT_WALL_CONTACTS] = wall_contacts
        if max_ratio > stats[c, STAT_MAX_OVERLAP]:
            stats[c, STAT_MAX_OVERLAP] = max_ratio
        stats[c, STAT_ENERGY] += energy


@cpu_launcher
def scan_state(x, v, n, box_lo, box_hi, periodic, nchunks):
    """First index with a non-finite position/velocity, and first index outside a non-periodic
    extent of the domain, per chunk (-1: none). Returns an (nchunks, 2) int64 array."""
    out = np.full((nchunks, 2), -1, dtype=np.int64)
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        for i in range(c * step, min(n, (c + 1) * step)):
            bad = False
            outside = False
            for a in range(3):
                xa = x[i, a]
                va = v[i, a]
                if not (np.isfinite(xa) and np.isfinite(va)):
                    bad = True
                elif not periodic[a] and (xa < box_lo[a] or xa > box_hi[a]):
                    outside = True
            if bad and out[c, 0] < 0:
                out[c, 0] = i
            if outside and out[c, 1] < 0:
                out[c, 1] = i
    return out
