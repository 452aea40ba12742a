"""Shared helpers of the orderings: integer cell coordinates of (possibly unwrapped) positions."""

from __future__ import annotations

import math

import numpy as np

from ..jit import body, cpu_serial

MAX_BITS_PER_AXIS = 21
"""At most 21 bits per axis, so that a 3-axis interleaved code fits in 63 bits (int64)."""


@body
def cell_coordinate(xa, lo, length, ncell, periodic):
    """Integer cell coordinate [-] of position ``xa`` [m] on an axis of ``ncell`` cells over
    [lo, lo + length): wrapped on a periodic axis, clamped otherwise; NaN goes to cell 0."""
    u = (xa - lo) / length
    if not (u == u):
        return 0
    if periodic:
        u -= math.floor(u)
    c = int(math.floor(u * ncell)) if abs(u) < 1e6 else (0 if u < 0 else ncell - 1)
    if c < 0:
        c = 0
    if c >= ncell:
        c = ncell - 1
    return c


def cells_and_bits(length: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Cells per axis [-] for cells about ``cell_size`` [m] wide (at least 1, at most 2^21), and
    the bits per axis needed to number them (0 for an axis with a single cell)."""
    ncell = np.maximum(1, np.floor(np.asarray(length, float) / float(cell_size))).astype(np.int64)
    ncell = np.minimum(ncell, 2 ** MAX_BITS_PER_AXIS)
    bits = np.array([int(math.ceil(math.log2(c))) if c > 1 else 0 for c in ncell], np.int64)
    return ncell, bits


@cpu_serial
def wrapped_positions(x, lo, length, periodic):
    """Copy of x [m] with periodic axes wrapped into [lo, lo + length) and NaN replaced by lo."""
    n = x.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            v = x[i, a]
            if not (v == v):
                v = lo[a]
            elif periodic[a]:
                v = lo[a] + (v - lo[a]) - length[a] * math.floor((v - lo[a]) / length[a])
            out[i, a] = v
    return out
