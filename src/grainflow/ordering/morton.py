"""Morton (Z-order) ordering on a uniform grid of cells about one mean diameter wide.

The integer cell coordinates (c_x, c_y, c_z) are bit-interleaved into one Z-number (Morton 1966,
"A computer oriented geodetic data base and a new technique in file sequencing", IBM report)
and the particles are sorted by it with a stable LSD radix sort. Particles close in space get
close indices, at every scale, which is what makes the neighbour gathers cache friendly.

Bit order (the convention of this module): from the most significant end, level by level, the
bit of x, then of y, then of z; an axis with a single cell contributes no bits, and an axis
with fewer cells than another stops contributing at the levels it does not have. So for a flat
(one cell in z) 8 x 8 grid, (c_x, c_y) = (3, 4) = (011, 100) gives x2 y2 x1 y1 x0 y0 = 011010 = 26.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from ..jit import body, cpu_launcher, cpu_serial
from ._grid import cell_coordinate, cells_and_bits

RADIX_BITS = 11


@body
def interleave(c0, c1, c2, b0, b1, b2):
    """Z-number of integer cell coordinates (c0, c1, c2) with b0, b1, b2 bits per axis."""
    top = max(b0, max(b1, b2))
    code = 0
    for b in range(top - 1, -1, -1):
        if b < b0:
            code = (code << 1) | ((c0 >> b) & 1)
        if b < b1:
            code = (code << 1) | ((c1 >> b) & 1)
        if b < b2:
            code = (code << 1) | ((c2 >> b) & 1)
    return code


@cpu_serial
def morton_code(c0, c1, c2, b0, b1, b2):
    """Callable (from Python) form of :func:`interleave`."""
    return interleave(c0, c1, c2, b0, b1, b2)


@cpu_launcher
def morton_codes(x, lo, length, periodic, ncell, bits):
    """Z-number [-] of the cell holding each position x [m] (ncell cells per axis)."""
    n = x.shape[0]
    out = np.empty(n, dtype=np.int64)
    for i in prange(n):
        c0 = cell_coordinate(x[i, 0], lo[0], length[0], ncell[0], periodic[0])
        c1 = cell_coordinate(x[i, 1], lo[1], length[1], ncell[1], periodic[1])
        c2 = cell_coordinate(x[i, 2], lo[2], length[2], ncell[2], periodic[2])
        out[i] = interleave(c0, c1, c2, bits[0], bits[1], bits[2])
    return out


@cpu_serial
def radix_argsort(keys, key_bits):
    """Stable argsort of non-negative int64 ``keys`` below 2^key_bits (LSD radix sort,
    RADIX_BITS per pass): returns perm with keys[perm] non-decreasing, ties in index order."""
    n = keys.shape[0]
    perm = np.arange(n)
    if n < 2 or key_bits <= 0:
        return perm
    tmp = np.empty(n, dtype=np.int64)
    nb = 1 << RADIX_BITS
    mask = nb - 1
    counts = np.empty(nb + 1, dtype=np.int64)
    shift = 0
    while shift < key_bits:
        counts[:] = 0
        for s in range(n):
            counts[((keys[perm[s]] >> shift) & mask) + 1] += 1
        for b in range(nb):
            counts[b + 1] += counts[b]
        for s in range(n):
            i = perm[s]
            d = (keys[i] >> shift) & mask
            tmp[counts[d]] = i
            counts[d] += 1
        perm, tmp = tmp, perm
        shift += RADIX_BITS
    return perm


def morton_order(x: np.ndarray, radius: np.ndarray, domain, cell_size: float | None = None,
                 **_) -> np.ndarray:
    """Permutation (new index k holds old perm[k]) sorting particles by the Z-number of their
    cell; cells are about ``cell_size`` [m] wide (default: the mean diameter)."""
    n = x.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    size = float(cell_size) if cell_size else 2.0 * float(np.mean(radius))
    ncell, bits = cells_and_bits(domain.length, size)
    codes = morton_codes(x, domain.lo_array, domain.length, domain.periodic_array, ncell, bits)
    return radix_argsort(codes, int(bits.sum()))
