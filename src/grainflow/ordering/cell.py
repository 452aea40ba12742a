"""Row-major order of the neighbour-grid cells (the AMReX / MFiX practice; the baseline).

Particles are counting-sorted into the cells of the neighbour search (cells at least one
cutoff 2 r_max + skin wide, x fastest, then y, then z), keeping their current relative order
inside a cell: the ``sorted_index`` of :func:`grainflow.neighbors.cell_grid.bin_particles`.
"""

from __future__ import annotations

import numpy as np

from ..neighbors.cell_grid import bin_particles, grid_shape
from ._grid import wrapped_positions


def cell_order(x: np.ndarray, radius: np.ndarray, domain, cutoff: float | None = None,
               **_) -> np.ndarray:
    """Permutation (new index k holds old perm[k]) in row-major neighbour-cell order; ``cutoff``
    [m] is the neighbour cutoff (default 2.2 r_max, i.e. a skin of 0.1 d)."""
    n = x.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    cut = float(cutoff) if cutoff else 2.2 * float(radius.max())
    lo, length, per = domain.lo_array, domain.length, domain.periodic_array
    xw = wrapped_positions(x, lo, length, per)
    ncell = grid_shape(length, cut, n)
    _, _, sorted_index = bin_particles(xw, n, lo, length, ncell)
    return sorted_index.astype(np.int64)
