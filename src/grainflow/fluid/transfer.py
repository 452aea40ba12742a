"""Particle-grid transfer: deposition of particle quantities onto the fluid grid's cells and
interpolation of cell values to particle positions, with the same trilinear weights, so the
two are adjoint (sum_p a_p I(f)(x_p) = sum_c D(a)_c f_c) and deposition conserves what it
spreads (each particle's weights sum to 1).

Weights along one axis: with s = (x - lo) / h - 1/2, the two nearest cell centres
i = floor(s) and i + 1 get 1 - (s - i) and s - i. On a periodic axis the indices wrap; at a
wall a weight that falls in the ghost cell beyond it folds back into the cell it mirrors (the
cell next to the wall, as MFiX folds its deposition weights), so nothing is lost at walls and
a particle between the wall and the first centre interpolates that cell's value. Positions
outside the box are clamped to it. The optional diffusion filter (``filter_width``,
:mod:`grainflow.fluid.filter`) acts on the deposited fields after this and on the fields
before interpolation; being symmetric, it keeps the two adjoint.
"""

import math

from ..jit import body, cpu_serial


@body
def axis_weights(x, lo, h, n, periodic):
    """(i0, i1, w0, w1): the two cells of a position x [m] along one axis of n cells of
    size h [m] from lo [m], and their weights (w0 + w1 = 1)."""
    s = (x - lo) / h - 0.5
    if not periodic:
        s = min(max(s, -0.5), n - 0.5)
    i = int(math.floor(s))
    f = s - i
    i0 = i
    i1 = i + 1
    if periodic:
        i0 = i0 % n
        i1 = i1 % n
    else:
        i0 = min(max(i0, 0), n - 1)
        i1 = min(max(i1, 0), n - 1)
    return i0, i1, 1.0 - f, f


@body
def cell_weights(x, p, lo, h, cells, periodic):
    """The 8 cells around particle p and their trilinear weights: (ix0, ix1, iy0, iy1, iz0,
    iz1, wx0, wx1, wy0, wy1, wz0, wz1); corner (a, b, c) in {0, 1}^3 is cell
    (ix_a, iy_b, iz_c) with weight wx_a wy_b wz_c."""
    ix0, ix1, wx0, wx1 = axis_weights(x[p, 0], lo[0], h[0], cells[0], periodic[0])
    iy0, iy1, wy0, wy1 = axis_weights(x[p, 1], lo[1], h[1], cells[1], periodic[1])
    iz0, iz1, wz0, wz1 = axis_weights(x[p, 2], lo[2], h[2], cells[2], periodic[2])
    return ix0, ix1, iy0, iy1, iz0, iz1, wx0, wx1, wy0, wy1, wz0, wz1


@body
def corner(c, around):
    """Cell (ix, iy, iz) and weight of corner c = a + 2 b + 4 c' (a, b, c' in {0, 1}) of the
    8 cells ``around`` a particle (:func:`cell_weights`)."""
    ix, wx = (around[1], around[7]) if c & 1 else (around[0], around[6])
    iy, wy = (around[3], around[9]) if c & 2 else (around[2], around[8])
    iz, wz = (around[5], around[11]) if c & 4 else (around[4], around[10])
    return ix, iy, iz, wx * wy * wz


@cpu_serial
def deposit(x, values, lo, h, cells, periodic, out):
    """Add each particle's ``values`` (n, k) into the cells around it, trilinearly, into
    ``out`` (nx, ny, nz, k) (not zeroed first)."""
    for p in range(x.shape[0]):
        around = cell_weights(x, p, lo, h, cells, periodic)
        for c in range(8):
            ix, iy, iz, w = corner(c, around)
            for k in range(values.shape[1]):
                out[ix, iy, iz, k] += w * values[p, k]


@cpu_serial
def interpolate(x, field, lo, h, cells, periodic, out):
    """Each particle's trilinear interpolation of ``field`` (nx, ny, nz, k) into ``out``
    (n, k), with the weights of :func:`deposit`."""
    for p in range(x.shape[0]):
        around = cell_weights(x, p, lo, h, cells, periodic)
        for k in range(field.shape[3]):
            out[p, k] = 0.0
        for c in range(8):
            ix, iy, iz, w = corner(c, around)
            for k in range(field.shape[3]):
                out[p, k] += w * field[ix, iy, iz, k]
