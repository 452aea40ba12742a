"""Uniform cell grid: bins particle centres into cells at least one cutoff wide (counting sort)."""

import functools
import math

import numpy as np
from numba import prange

from ..jit import cpu_launcher, cpu_serial


def read_only(a: np.ndarray) -> np.ndarray:
    """``a`` itself if it is read-only, else a read-only view of it (the kernels are compiled
    for the read-only box arrays a Domain holds; a writable array would compile them again)."""
    if not a.flags.writeable:
        return a
    view = a.view()
    view.setflags(write=False)
    return view


def grid_shape(box_len: np.ndarray, cutoff: float, n: int) -> np.ndarray:
    """Number of cells per axis [-]: as many as fit with cell size >= cutoff [m], at least 1,
    coarsened so that there are at most max(4 n, 64) cells (a dilute system in a large box
    would otherwise allocate a cell array far larger than its particle arrays)."""
    b0, b1, b2 = (float(b) for b in box_len)
    return np.array(_grid_cells(b0, b1, b2, float(cutoff), max(4 * int(n), 64)),
                    dtype=np.int64)


@functools.lru_cache(maxsize=256)
def _grid_cells(b0: float, b1: float, b2: float, cutoff: float, limit: int) -> tuple:
    """grid_shape's cell counts, remembered per (box, cutoff, cell limit): the coarsening loop
    runs about 15 times for a few particles in a large box (25 us per rebuild of a
    two-particle system); in Python integers, the same truncations as NumPy's."""
    cells = [max(1, int(math.floor(b / cutoff))) for b in (b0, b1, b2)]
    while cells[0] * cells[1] * cells[2] > limit:
        cells = [max(1, int(c * 0.8)) for c in cells]
    return tuple(cells)


def bin_particles(x, n, box_lo, box_len, ncell):
    """Counting sort of particle centres into cells.

    Returns (cell_of [n], cell_start [ncells + 1], sorted_index [n]): the particles of cell c are
    sorted_index[cell_start[c]:cell_start[c+1]], in increasing index order. Positions outside the
    box are clamped into the edge cells (periodic axes are wrapped by the caller before binning).
    The cells are found in parallel (:func:`cells_of`, three divisions per particle: most of
    the serial binning's time), the sort is serial (:func:`counting_sort`)."""
    cell_of = np.empty(n, dtype=np.int64)
    cells_of(x, n, box_lo, box_len, ncell, cell_of)
    cell_start, sorted_index = counting_sort(cell_of, ncell[0] * ncell[1] * ncell[2])
    return cell_of, cell_start, sorted_index


@cpu_launcher
def cells_of(x, n, box_lo, box_len, ncell, cell_of):
    """cell_of[i] = the cell [-] (x fastest) holding centre x[i] [m], clamped into the grid."""
    for i in prange(n):
        c0 = int(math.floor((x[i, 0] - box_lo[0]) / box_len[0] * ncell[0]))
        c1 = int(math.floor((x[i, 1] - box_lo[1]) / box_len[1] * ncell[1]))
        c2 = int(math.floor((x[i, 2] - box_lo[2]) / box_len[2] * ncell[2]))
        c0 = min(max(c0, 0), ncell[0] - 1)
        c1 = min(max(c1, 0), ncell[1] - 1)
        c2 = min(max(c2, 0), ncell[2] - 1)
        cell_of[i] = (c2 * ncell[1] + c1) * ncell[0] + c0


@cpu_serial
def counting_sort(cell_of, total):
    """(cell_start [total + 1], sorted_index [n]) of the particles by cell, in increasing index
    order inside a cell."""
    n = cell_of.shape[0]
    counts = np.zeros(total + 1, dtype=np.int64)
    for i in range(n):
        counts[cell_of[i] + 1] += 1
    for c in range(total):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    sorted_index = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell_of[i]
        sorted_index[fill[c]] = i
        fill[c] += 1
    return counts, sorted_index


@cpu_serial
def neighbor_cell_offsets(ncell, periodic):
    """Per axis, the distinct cell shifts (-1, 0, +1) worth visiting, as a (3, 3) array padded
    with a sentinel 99, so a grid with 1 or 2 cells along a periodic axis visits no cell twice."""
    out = np.full((3, 3), 99, dtype=np.int64)
    for a in range(3):
        if ncell[a] >= 3:
            out[a, 0] = -1
            out[a, 1] = 0
            out[a, 2] = 1
        elif ncell[a] == 2:
            out[a, 0] = 0
            out[a, 1] = 1 if periodic[a] else -1
            if not periodic[a]:
                out[a, 2] = 1
        else:
            out[a, 0] = 0
    return out
