"""The diffusion filter of deposited and interpolated fields (issue 13; MFiX's
``DES_DIFFUSE_WIDTH``, SediFoam's diffusion-based averaging, Sun & Xiao 2015): the field is
smoothed by solving d(phi)/d(tau) = laplacian(phi) over a pseudo-time T chosen so that a point
value spreads into a Gaussian of full width at half maximum ``width`` [m]: variance
sigma^2 = 2 T per axis and FWHM = 2 sqrt(2 ln 2) sigma, so T = width^2 / (16 ln 2) [m^2].

Explicit steps of the 7-point Laplacian on the cell-centred grid, with zero flux through walls
(the ghost cell holds the wall cell's value) and wrap-around on periodic axes. The filter is
conservative (the Laplacian with zero-flux walls sums to zero: the total is kept) and
symmetric (its matrix is symmetric on a uniform grid), so a filtered deposition and a filtered
interpolation stay adjoint. Each step moves a value's variance along an axis by exactly
2 dtau (the kernel [r, 1 - 2 r, r] with r = dtau / h^2), so on a periodic grid the filtered
point value has variance 2 T per axis exactly; the step count keeps the kernel non-negative
(sum over axes of 2 dtau / h^2 <= 1).
"""

from __future__ import annotations

import math

import numpy as np


def pseudo_time(width: float) -> float:
    """T [m^2] of a filter of full width at half maximum ``width`` [m]."""
    return width * width / (16.0 * math.log(2.0))


def diffusion_filter(field: np.ndarray, h, periodic, width: float) -> np.ndarray:
    """``field`` (nx, ny, nz, ...) smoothed to a Gaussian FWHM of ``width`` [m] (0: returned
    unchanged), on cells of size ``h`` (3,) [m] with ``periodic`` (3,) axes. Returns a new
    array."""
    if not (math.isfinite(width) and width >= 0.0):
        raise ValueError(f"fluid.filter_width: expected a length >= 0 m, got {width!r}")
    out = np.array(field, dtype=np.float64)
    if width == 0.0:
        return out
    h = np.asarray(h, dtype=np.float64)
    total = pseudo_time(width)
    steps = max(1, math.ceil(2.0 * total * float(np.sum(1.0 / h ** 2))))
    dtau = total / steps
    for _ in range(steps):
        change = np.zeros_like(out)
        for axis in range(3):
            if periodic[axis]:
                up = np.roll(out, -1, axis=axis)
                down = np.roll(out, 1, axis=axis)
            else:
                idx = np.arange(out.shape[axis])
                up = np.take(out, np.minimum(idx + 1, idx[-1]), axis=axis)
                down = np.take(out, np.maximum(idx - 1, 0), axis=axis)
            change += (up - 2.0 * out + down) * (dtau / h[axis] ** 2)
        out += change
    return out
