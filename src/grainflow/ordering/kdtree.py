"""Morton order on a kD-tree partition, for non-uniform particle distributions.

The particles are split recursively at the median along the widest side of each node's box
(the root's box is the particles' bounding box; a split at the median value v gives the lower
child the upper bound v and the upper child the lower bound v along that axis), or cycling
x, y, z, down to a common depth D = ceil(log2(n / leaf_size)), so every leaf holds
floor or ceil of n / 2^D particles. Leaf L's key is the D bits of its split path (0 = lower
half); leaves are ordered by that key (the depth-first order of the tree) and the particles
inside a leaf by a local Morton code of their position on a grid of about one mean diameter
over the leaf's bounding box. Dense regions get small leaves and sparse ones large leaves,
so the memory blocks follow the particles rather than the box (the kD-tree variant of the
space-filling-curve reordering; Morton 1966 for the code, Bentley 1975 for the kD-tree).
"""

from __future__ import annotations

import math

import numpy as np

from numba import prange

from ..jit import cpu_launcher, cpu_serial
from ._grid import wrapped_positions
from .morton import interleave

DEFAULT_LEAF_SIZE = 32


@cpu_serial
def _select(idx, x, axis, lo, hi, kth):
    """Rearrange idx[lo:hi] so that idx[kth] holds the kth smallest x[., axis], smaller or
    equal keys before it and larger or equal after it (Hoare / Wirth quickselect)."""
    left = lo
    right = hi - 1
    while right > left:
        m = (left + right) // 2
        a = x[idx[left], axis]
        b = x[idx[m], axis]
        c = x[idx[right], axis]
        pivot = max(min(a, b), min(max(a, b), c))
        i = left
        j = right
        while i <= j:
            while x[idx[i], axis] < pivot:
                i += 1
            while x[idx[j], axis] > pivot:
                j -= 1
            if i <= j:
                t = idx[i]
                idx[i] = idx[j]
                idx[j] = t
                i += 1
                j -= 1
        if kth <= j:
            right = j
        elif kth >= i:
            left = i
        else:
            break


@cpu_launcher
def _kd_partition(x, depth, widest, cell_size):
    """Returns (perm, leaf_start): leaf k is perm[leaf_start[k]:leaf_start[k+1]], leaves in
    split-path order, each sorted by a local Morton code of cells ``cell_size`` [m] wide.

    The nodes of one level, and the leaves, own disjoint ranges of ``idx``, so they are
    processed in parallel; the result does not depend on the thread count."""
    n = x.shape[0]
    idx = np.arange(n)
    bounds = np.zeros(2, dtype=np.int64)
    bounds[1] = n
    # node boxes: the root's is the particles' bounding box; a split at value v along an axis
    # gives the lower child hi = v and the upper child lo = v there (no pass over the
    # particles to find a node's widest side)
    box = np.empty((1, 6))
    for a in range(3):
        box[0, a] = np.inf
        box[0, 3 + a] = -np.inf
    for q in range(n):
        for a in range(3):
            box[0, a] = min(box[0, a], x[q, a])
            box[0, 3 + a] = max(box[0, 3 + a], x[q, a])
    for level in range(depth):
        nseg = bounds.shape[0] - 1
        nb = np.empty(2 * nseg + 1, dtype=np.int64)
        nbox = np.empty((2 * nseg, 6))
        for s in prange(nseg):
            lo = bounds[s]
            hi = bounds[s + 1]
            axis = level % 3
            if widest:
                best = -1.0
                for a in range(3):
                    if box[s, 3 + a] - box[s, a] > best:
                        best = box[s, 3 + a] - box[s, a]
                        axis = a
            mid = (lo + hi) // 2
            if hi - lo > 1:
                _select(idx, x, axis, lo, hi, mid)
            split = x[idx[mid], axis] if hi > lo else box[s, axis]
            for c in range(6):
                nbox[2 * s, c] = box[s, c]
                nbox[2 * s + 1, c] = box[s, c]
            nbox[2 * s, 3 + axis] = split
            nbox[2 * s + 1, axis] = split
            nb[2 * s] = lo
            nb[2 * s + 1] = mid
        nb[2 * nseg] = n
        bounds = nb
        box = nbox
    # local Morton order inside each leaf (insertion sort: leaves are small)
    keys = np.empty(n, dtype=np.int64)
    for s in prange(bounds.shape[0] - 1):
        lo = bounds[s]
        hi = bounds[s + 1]
        if hi - lo < 2:
            continue
        nc = np.empty(3, dtype=np.int64)
        bits = np.empty(3, dtype=np.int64)
        mn = np.empty(3)
        for a in range(3):
            m0 = np.inf
            m1 = -np.inf
            for q in range(lo, hi):
                v = x[idx[q], a]
                m0 = min(m0, v)
                m1 = max(m1, v)
            mn[a] = m0
            c = int((m1 - m0) / cell_size) + 1
            c = min(c, 1 << 20)
            nc[a] = c
            bits[a] = int(math.ceil(math.log2(c))) if c > 1 else 0
        for q in range(lo, hi):
            i = idx[q]
            c0 = min(int((x[i, 0] - mn[0]) / cell_size), nc[0] - 1)
            c1 = min(int((x[i, 1] - mn[1]) / cell_size), nc[1] - 1)
            c2 = min(int((x[i, 2] - mn[2]) / cell_size), nc[2] - 1)
            keys[q] = interleave(c0, c1, c2, bits[0], bits[1], bits[2])
        for q in range(lo + 1, hi):
            k = keys[q]
            i = idx[q]
            r = q - 1
            while r >= lo and keys[r] > k:
                keys[r + 1] = keys[r]
                idx[r + 1] = idx[r]
                r -= 1
            keys[r + 1] = k
            idx[r + 1] = i
    return idx, bounds


def tree_depth(n: int, leaf_size: int) -> int:
    """Depth D [-] of the tree: the smallest with n / 2^D <= leaf_size."""
    if n <= leaf_size:
        return 0
    return int(math.ceil(math.log2(n / float(leaf_size))))


def kdtree_leaves(x: np.ndarray, radius: np.ndarray, domain, leaf_size: int = DEFAULT_LEAF_SIZE,
                  axis: str = "widest", cell_size: float | None = None):
    """(perm, leaf_start) of the kD-tree ordering (see the module docstring): new index k holds
    old perm[k]; leaf k occupies the new indices leaf_start[k] .. leaf_start[k+1] - 1."""
    if axis not in ("widest", "cycle"):
        raise ValueError(f"kd-tree axis rule must be 'widest' or 'cycle', got {axis!r}")
    n = x.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(1, np.int64)
    xw = wrapped_positions(x, domain.lo_array, domain.length, domain.periodic_array)
    size = float(cell_size) if cell_size else 2.0 * float(np.mean(radius))
    return _kd_partition(xw, tree_depth(n, int(leaf_size)), axis == "widest", size)


def kdtree_order(x: np.ndarray, radius: np.ndarray, domain, leaf_size: int = DEFAULT_LEAF_SIZE,
                 axis: str = "widest", **_) -> np.ndarray:
    """Permutation (new index k holds old perm[k]) of the kD-tree Morton ordering."""
    return kdtree_leaves(x, radius, domain, leaf_size, axis)[0]
