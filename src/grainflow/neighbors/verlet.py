"""Verlet (half) neighbour list with skin, automatic capacity growth and contact history.

The list is explicit state (DESIGN.md practice 3): reference positions, skin, per-particle
capacity with an overflow check, a rebuild counter. Pairs (i, j) are stored once, built with
i < j in array order (a permutation without rebuild, :meth:`NeighborList.permute`, may leave
i > j until the next build), packed by owner (CSR): ``partners[s] = j`` for the slots
``start[i] <= s < start[i + 1]`` of owner i; slot s also holds the tangential spring of that
pair, seen from i (``history[s]``). The build fills padded rows of ``capacity`` slots per
particle (its scratch), then packs them. A pair is listed when its centre distance is below
r_i + r_j + skin; the list stays exact while no particle has moved more than skin / 2 since the
build. On overflow the capacity grows and the build is redone: a caller never sees it.

History is keyed by persistent ids (practice 4): at each rebuild the spring of pair
(id_a, id_b) is looked up in the old list under either owner, and negated when the owner
changed, so rebuilds, reordering and particle removal can neither lose nor misassign it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ..jit import body, cpu_chunk, cpu_launcher, cpu_serial
from .cell_grid import bin_particles, grid_shape, neighbor_cell_offsets, read_only

INITIAL_CAPACITY = 8
_NO_IDS = np.zeros(0, dtype=np.int64)
"""The id map of a first build (no old list to carry springs from)."""
GROWTH = 1.5


@body
def _cell_image(q, nc, periodic):
    """Cell coordinate ``q`` [-] on an axis of ``nc`` cells mapped into the grid: (q', w,
    inside), w the box lengths (-1, 0, +1) to add to a coordinate found there on a periodic
    axis; ``inside`` False where q lies beyond a non-periodic face (no such cell)."""
    if 0 <= q < nc:
        return q, 0, True
    if not periodic:
        return q, 0, False
    w = -1 if q < 0 else 1
    return q - w * nc, w, True


@cpu_launcher
def _build_half_list(x, radius, n, skin, box_len, ncell, periodic, cell_of, cell_start,
                     sorted_index, offsets, partners, images, count):
    """Pairs (i, j > i) closer than r_i + r_j + skin. ``images[i, k]`` is the periodic image
    code of the partner, (sx + 1) + 3 (sy + 1) + 9 (sz + 1) with s in {-1, 0, 1} the number of
    box lengths to add to x_j (see :func:`image_shifts`); positions must be wrapped into the box.
    Axes with fewer than 3 cells use the minimum image instead of the cell offset."""
    cap = partners.shape[1]
    nx = ncell[0]
    ny = ncell[1]
    nz = ncell[2]
    for owner in prange(n):
        i = np.uint64(owner)       # unsigned indices: no negative-index wraparound
        ci = cell_of[i]
        c = (ci % nx, (ci // nx) % ny, ci // (nx * ny))
        xi = x[i, 0]
        yi = x[i, 1]
        zi = x[i, 2]
        reach_i = radius[i] + skin
        k = 0
        for a2 in range(3):
            s2 = offsets[2, a2]
            if s2 == 99:
                continue
            q2, w2, inside = _cell_image(c[2] + s2, nz, periodic[2])
            if not inside:
                continue
            for a1 in range(3):
                s1 = offsets[1, a1]
                if s1 == 99:
                    continue
                q1, w1, inside = _cell_image(c[1] + s1, ny, periodic[1])
                if not inside:
                    continue
                for a0 in range(3):
                    s0 = offsets[0, a0]
                    if s0 == 99:
                        continue
                    q0, w0, inside = _cell_image(c[0] + s0, nx, periodic[0])
                    if not inside:
                        continue
                    cell = (q2 * ny + q1) * nx + q0
                    for s in range(np.uint64(cell_start[cell]), np.uint64(cell_start[cell + 1])):
                        j = np.uint64(sorted_index[s])
                        if j <= i:
                            continue
                        # image of j next to i: x_j + w L on axes with >= 3 cells
                        i0 = w0 if nx >= 3 else _nearest_image(x[j, 0] - xi, box_len[0],
                                                               periodic[0])
                        i1 = w1 if ny >= 3 else _nearest_image(x[j, 1] - yi, box_len[1],
                                                               periodic[1])
                        i2 = w2 if nz >= 3 else _nearest_image(x[j, 2] - zi, box_len[2],
                                                               periodic[2])
                        dx = x[j, 0] + i0 * box_len[0] - xi
                        dy = x[j, 1] + i1 * box_len[1] - yi
                        dz = x[j, 2] + i2 * box_len[2] - zi
                        cut = reach_i + radius[j]
                        if dx * dx + dy * dy + dz * dz < cut * cut:
                            if k < cap:
                                partners[i, k] = j
                                images[i, k] = (i0 + 1) + 3 * (i1 + 1) + 9 * (i2 + 1)
                            k += 1
        count[i] = k


HALF_STENCIL_ROWS = np.array([(0, 0, 0), (1, 0, -1), (-1, 1, -1), (0, 1, -1), (1, 1, -1)],
                             dtype=np.int64)
"""The own cell and the 13 'forward' neighbour cells (every pair of cells visited once) as
five rows of cells consecutive along x: (dy, dz, first dx), each row running to dx = +1.
Row 0 is the own cell (partners after the owner) and its +x neighbour; in this order the
cells are the half stencil's (0, 0, 0), (1, 0, 0), (-1..1, 1, 0), (-1..1, -1..1, 1)."""


@body
def _scan_slots(q_lo, q_hi, spheres, sorted_index, xi, yi, zi, reach_i, sx, sy, sz, code, i, k,
                partners, images):
    """Append to row i (k entries so far; returns the new k) the particles of sorted slots
    q_lo .. q_hi - 1 whose centre, shifted by (sx, sy, sz) [m], is closer to (xi, yi, zi) [m]
    than reach_i + r_j [m] (``spheres[q]`` = x, y, z, r of slot q), with image ``code``. Slots
    past the row's capacity are counted, not written (the build grows it and redoes)."""
    cap = partners.shape[1]
    for q in range(np.uint64(q_lo), np.uint64(q_hi)):
        dx = spheres[q, 0] + sx - xi
        dy = spheres[q, 1] + sy - yi
        dz = spheres[q, 2] + sz - zi
        cut = reach_i + spheres[q, 3]
        if dx * dx + dy * dy + dz * dz < cut * cut:
            if k < cap:
                partners[i, k] = sorted_index[q]
                images[i, k] = code
            k += 1
    return k


@cpu_chunk
def _half_rows_chunk(r_lo, r_hi, spheres, sorted_index, cell_start, ncell, periodic, box_len,
                     rows, skin, partners, images, count):
    """The rows of the grid (cells with the same y and z) r_lo .. r_hi - 1 of
    :func:`_build_half_rows`: every particle in them, in cell order."""
    nx = ncell[0]
    ny = ncell[1]
    nz = ncell[2]
    for r in range(r_lo, r_hi):
        c1 = r % ny
        c2 = r // ny
        for c0 in range(nx):
            cell = r * nx + c0
            for p in range(np.uint64(cell_start[cell]), np.uint64(cell_start[cell + 1])):
                i = np.uint64(sorted_index[p])
                xi = spheres[p, 0]
                yi = spheres[p, 1]
                zi = spheres[p, 2]
                reach_i = spheres[p, 3] + skin
                k = 0
                for w in range(rows.shape[0]):
                    q1, w1, inside1 = _cell_image(c1 + rows[w, 0], ny, periodic[1])
                    q2, w2, inside2 = _cell_image(c2 + rows[w, 1], nz, periodic[2])
                    if not (inside1 and inside2):
                        continue
                    base = (q2 * ny + q1) * nx
                    sy = w1 * box_len[1]
                    sz = w2 * box_len[2]
                    dx_lo = rows[w, 2]
                    own = w == 0
                    if c0 + dx_lo >= 0 and c0 + 1 < nx:
                        # no cell of the row across an x face: its slots are one range
                        q_lo = p + 1 if own else cell_start[base + c0 + dx_lo]
                        k = _scan_slots(q_lo, cell_start[base + c0 + 2], spheres, sorted_index,
                                        xi, yi, zi, reach_i, 0.0, sy, sz,
                                        1 + 3 * (w1 + 1) + 9 * (w2 + 1), i, k, partners, images)
                        continue
                    for dxc in range(dx_lo, 2):
                        q0, w0, inside = _cell_image(c0 + dxc, nx, periodic[0])
                        if not inside:
                            continue
                        q_lo = p + 1 if (own and dxc == 0) else cell_start[base + q0]
                        k = _scan_slots(q_lo, cell_start[base + q0 + 1], spheres, sorted_index,
                                        xi, yi, zi, reach_i, w0 * box_len[0], sy, sz,
                                        (w0 + 1) + 3 * (w1 + 1) + 9 * (w2 + 1), i, k, partners,
                                        images)
                count[i] = k


@cpu_launcher
def _build_half_rows(chunk_rows, spheres, sorted_index, cell_start, ncell, periodic, box_len,
                     rows, skin, partners, images, count):
    """Pairs (i, j) closer than r_i + r_j + skin [m], each found once from its owner's side:
    the own cell's later particles (j > i: a cell's slots are in increasing index order) and
    the 13 forward cells (:data:`HALF_STENCIL_ROWS`), chunk c taking the grid rows
    chunk_rows[c] .. chunk_rows[c + 1] - 1 (:func:`row_bounds`). ``spheres[q]`` holds x, y,
    z, r of sorted slot q (positions wrapped into the box). Needs at least 3 cells along every periodic axis.
    Image codes as in :func:`_build_half_list`.

    Why rows: at phi 0.3 a cell holds 0.8 particles on average, so the per-cell loop heads
    (14 per particle) cost as much as the candidates; three cells consecutive along x are one
    range of sorted slots, five ranges per particle in the grid's interior. The cells and the
    slots are visited in the half stencil's order, so a row lists its partners in the same
    order as a per-cell loop would."""
    for c in prange(chunk_rows.shape[0] - 1):
        _half_rows_chunk(chunk_rows[c], chunk_rows[c + 1], spheres, sorted_index, cell_start,
                         ncell, periodic, box_len, rows, skin, partners, images, count)


@cpu_launcher
def _gather_spheres(x, radius, sorted_index, spheres):
    """spheres[q] = (x, y, z, r) [m] of particle sorted_index[q]: the build's candidates in
    cell order, contiguous."""
    for q in prange(sorted_index.shape[0]):
        i = sorted_index[q]
        spheres[q, 0] = x[i, 0]
        spheres[q, 1] = x[i, 1]
        spheres[q, 2] = x[i, 2]
        spheres[q, 3] = radius[i]


@cpu_serial
def row_bounds(cell_start, ncell, nchunks):
    """(nchunks + 1,) first grid row [-] of each chunk of :func:`_build_half_rows`: chunk c
    starts at the first row whose first cell's slot (the particles before it) exceeds
    c n / nchunks, so the chunks hold about equal numbers of particles."""
    nx = ncell[0]
    nrows = ncell[1] * ncell[2]
    n = cell_start[cell_start.shape[0] - 1]
    out = np.empty(nchunks + 1, dtype=np.int64)
    out[0] = 0
    r = 0
    for c in range(1, nchunks):
        target = n * c / nchunks
        while r < nrows and cell_start[r * nx] <= target:
            r += 1
        out[c] = r
    out[nchunks] = nrows
    return out


@body
def _nearest_image(d, length, periodic):
    """Integer number of box lengths to add to a separation d [m] for its minimum image."""
    if not periodic:
        return 0
    return -int(math.floor(d / length + 0.5))


_IMAGE_CODES = (np.stack([np.arange(27) % 3, (np.arange(27) // 3) % 3, np.arange(27) // 9],
                         axis=1) - 1).astype(np.float64)
"""(27, 3) shifts in box lengths (-1, 0, +1) of image code (sx+1)+3(sy+1)+9(sz+1)."""


def image_shifts(box_len: np.ndarray) -> np.ndarray:
    """(27, 3) table of the periodic shifts [m] that image code (sx+1)+3(sy+1)+9(sz+1) adds
    (the same products as the integer codes times box_len; built once per call from a
    constant table: 3 us instead of 50 per rebuild)."""
    return _IMAGE_CODES * box_len



@cpu_launcher
def _pack_rows(start, partners_rows, images_rows, partners, images, hist, carry, ids,
               old_index_of_id, old_ids, old_start, old_partners, old_hist):
    """Copy the first count slots of each padded build row into the packed (CSR) arrays (row
    i to slots start[i] .. start[i + 1] - 1) and give each pair its spring: with ``carry``, the
    pair's spring in the old list, looked up by persistent id under either owner (negated when
    the owner changed), 0 for a new pair; without, 0. One pass for both (they were two
    parallel regions)."""
    n_old_map = old_index_of_id.shape[0]
    for i in prange(start.shape[0] - 1):
        s0 = start[i]
        for k in range(start[i + 1] - s0):
            partners[s0 + k] = partners_rows[i, k]
            images[s0 + k] = images_rows[i, k]
        pi = ids[i]
        io = old_index_of_id[pi] if carry and pi < n_old_map else -1
        for s in range(start[i], start[i + 1]):
            hist[s, 0] = 0.0
            hist[s, 1] = 0.0
            hist[s, 2] = 0.0
            if not carry:
                continue
            pj = ids[partners[s]]
            found = False
            if io >= 0:
                for q in range(old_start[io], old_start[io + 1]):
                    if old_ids[old_partners[q]] == pj:
                        for a in range(3):
                            hist[s, a] = old_hist[q, a]
                        found = True
                        break
            if not found:
                jo = old_index_of_id[pj] if pj < n_old_map else -1
                if jo >= 0:
                    for q in range(old_start[jo], old_start[jo + 1]):
                        if old_ids[old_partners[q]] == pi:
                            for a in range(3):
                                hist[s, a] = -old_hist[q, a]
                            break


@cpu_launcher
def _max_displacement2(x, x_ref, n, nchunks):
    out = np.zeros(nchunks)
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        m = 0.0
        for i in range(c * step, min(n, (c + 1) * step)):
            dx = x[i, 0] - x_ref[i, 0]
            dy = x[i, 1] - x_ref[i, 1]
            dz = x[i, 2] - x_ref[i, 2]
            d = dx * dx + dy * dy + dz * dz
            if d > m or d != d:   # NaN forces a rebuild, which then reports the bad state
                m = d if d == d else np.inf
        out[c] = m
    return out


@cpu_launcher
def _kept_counts(keep, start, partners, out_count):
    """Pairs of each kept row whose partner is kept too (0 for a removed row)."""
    for i in prange(keep.shape[0]):
        c = 0
        if keep[i]:
            for s in range(start[i], start[i + 1]):
                if keep[partners[s]]:
                    c += 1
        out_count[i] = c


@cpu_launcher
def _compact_rows(keep, new_index, start, partners, images, hist, out_start, out_partners,
                  out_images, out_hist):
    """Rows and pairs of the kept particles, renumbered by ``new_index`` (order preserved)."""
    for i in prange(keep.shape[0]):
        if not keep[i]:
            continue
        t = out_start[new_index[i]]
        for s in range(start[i], start[i + 1]):
            j = partners[s]
            if keep[j]:
                out_partners[t] = new_index[j]
                out_images[t] = images[s]
                out_hist[t, 0] = hist[s, 0]
                out_hist[t, 1] = hist[s, 1]
                out_hist[t, 2] = hist[s, 2]
                t += 1


@cpu_launcher
def _permute_rows(perm, inv, start, partners, images, hist, out_start, out_partners,
                  out_images, out_hist):
    """Row k of the output is old row perm[k], its partners renumbered by ``inv`` (the inverse
    permutation); slot order, image codes and springs unchanged."""
    for k in prange(perm.shape[0]):
        i = perm[k]
        t = out_start[k]
        for s in range(start[i], start[i + 1]):
            out_partners[t] = inv[partners[s]]
            out_images[t] = images[s]
            out_hist[t, 0] = hist[s, 0]
            out_hist[t, 1] = hist[s, 1]
            out_hist[t, 2] = hist[s, 2]
            t += 1


@cpu_serial
def _index_by_id(old_ids, ids):
    """(max id + 1,) int64 map from a persistent id to its index in ``old_ids`` (-1: absent;
    ids of both arrays are within range)."""
    top = 0
    for k in range(old_ids.shape[0]):
        top = max(top, old_ids[k])
    for k in range(ids.shape[0]):
        top = max(top, ids[k])
    out = np.full(top + 1, -1, dtype=np.int64)
    for k in range(old_ids.shape[0]):
        out[old_ids[k]] = k
    return out


def row_starts(count: np.ndarray) -> np.ndarray:
    """(n + 1,) int64 offsets of the packed rows: row i holds slots start[i] .. start[i+1]-1."""
    start = np.empty(count.shape[0] + 1, dtype=np.int64)
    _prefix_sum(count, start)
    return start


@cpu_serial
def _prefix_sum(count, start):
    """start[0] = 0, start[i + 1] = start[i] + count[i] (int64): a compiled loop, 5-10x
    NumPy's cumsum on 1e4 counts (benchmarks/small_overheads.py)."""
    total = 0
    start[0] = 0
    for i in range(count.shape[0]):
        total += count[i]
        start[i + 1] = total


@cpu_serial
def _reverse_slots(start, partners, n):
    """The list seen from the partners' side: (rev_start (n + 1,), rev_slot (m,), slot_owner
    (m,)), int64: the slots where particle j is the partner are rev_slot[rev_start[j] ..
    rev_start[j + 1] - 1], in increasing slot order, and slot s belongs to owner
    slot_owner[s]. A counting sort, O(n + m)."""
    m = start[n]
    rev_start = np.zeros(n + 1, dtype=np.int64)
    slot_owner = np.empty(m, dtype=np.int64)
    for i in range(n):
        for s in range(start[i], start[i + 1]):
            slot_owner[s] = i
            rev_start[partners[s] + 1] += 1
    for j in range(n):
        rev_start[j + 1] += rev_start[j]
    fill = rev_start[:n].copy()
    rev_slot = np.empty(m, dtype=np.int64)
    for s in range(m):
        j = partners[s]
        rev_slot[fill[j]] = s
        fill[j] += 1
    return rev_start, rev_slot, slot_owner


def packed_from_rows(count, rows_partners, rows_images, rows_history):
    """The packed (CSR) partners, images and springs of padded rows (row i, slots k <
    count[i]); for a checkpoint written before the packed layout (format 2, issue 12)."""
    count = np.asarray(count)
    used = np.arange(np.asarray(rows_partners).shape[1])[None, :] < count[:, None]
    return [np.asarray(a)[used] for a in (rows_partners, rows_images, rows_history)]


def balanced_bounds(count: np.ndarray, nchunks: int,
                    start: np.ndarray | None = None) -> np.ndarray:
    """Chunk boundaries over particle indices with about equal work (pairs + 1) per chunk;
    ``start`` (:func:`row_starts` of ``count``), when given, saves its cumulative sum."""
    n = count.shape[0]
    if n == 0:
        return np.zeros(nchunks + 1, dtype=np.int64)
    if nchunks == 1:
        return np.array([0, n], dtype=np.int64)     # what the general case gives, 10x sooner
    if start is None:
        start = row_starts(count)
    return _balanced_cuts(start, nchunks)


@cpu_serial
def _balanced_cuts(start, nchunks):
    """Chunk boundaries [0, b_1, .., n]: b_k = 1 + the first i with work(i) >= k W / nchunks,
    work(i) = start[i + 1] + i + 1 (pairs and particles up to i) and W = work(n - 1), capped at
    n; a binary search per cut."""
    n = start.shape[0] - 1
    out = np.empty(nchunks + 1, dtype=np.int64)
    out[0] = 0
    out[nchunks] = n
    total = start[n] + n
    for c in range(1, nchunks):
        target = total * c / nchunks
        lo = 0
        hi = n          # work(n - 1) = total >= target: the answer is in [0, n - 1]
        while lo < hi:
            mid = (lo + hi) // 2
            if start[mid + 1] + mid + 1 >= target:
                hi = mid
            else:
                lo = mid + 1
        out[c] = min(lo + 1, n)
    return out


def _allocation(a: np.ndarray) -> np.ndarray:
    """The array that owns ``a``'s memory (``a`` itself, or the buffer it is a view of)."""
    return a.base if a.base is not None else a


def _spring_slots(previous: np.ndarray, m: int) -> np.ndarray:
    """m spring slots (m, 3) in the allocation of ``previous`` (a view: no allocation, no page
    faults) when it holds enough, else in a new one with room to grow (x GROWTH)."""
    buffer = _allocation(previous)
    if buffer.ndim == 2 and buffer.shape[0] >= m and buffer.dtype == np.float64:
        return buffer[:m]
    return np.empty((int(m * GROWTH) + 1, 3))[:m]


class NeighborList:
    """Half Verlet list of particle pairs within r_i + r_j + skin, with per-pair history, in a
    packed (CSR) layout: the pairs owned by particle i are the slots ``start[i]`` ..
    ``start[i + 1] - 1``.

    Attributes: ``start`` [n + 1] (int64 row offsets), ``count`` [n] (int32 pairs per row),
    ``partners`` [m] (int32), ``images`` [m] (int8 periodic image code of the partner,
    constant between builds since positions are wrapped only at a build), ``shifts`` [27, 3]
    (the shift [m] of each code), ``history`` [m, 3] (tangential springs [m]), ``x_ref``
    [n, 3] positions at the last build [m], ``rebuilds`` (builds so far), ``capacity``
    (partners per particle the build's padded rows hold, grows on overflow),
    ``overflows``; m = ``start[n]`` pairs. The packed arrays and spring buffers are views of
    allocations with room to grow (x GROWTH), reused across builds.

    Why packed: the pair pass reads and writes every listed spring each step; with padded
    rows (capacity slots of 24 B per particle, ~4 used in a settled bed) the springs of
    consecutive particles sit a row of 384 B apart, and on the 1e4 bed the padded layout made
    the pair pass 1.6x slower (docs/benchmarks.md, "Profile"). Packed springs also cut the
    list's memory from 2 x capacity x 24 B to 2 x (pairs per particle) x 24 B per particle.
    """

    def __init__(self, skin: float, capacity: int = INITIAL_CAPACITY):
        if not skin > 0.0:
            raise ValueError(f"neighbor skin must be > 0 m, got {skin}")
        self.skin = float(skin)
        self.capacity = int(capacity)
        self.rebuilds = 0
        self.overflows = 0
        self.start = np.zeros(1, dtype=np.int64)
        self.count = np.zeros(0, dtype=np.int32)
        self.partners = np.zeros(0, dtype=np.int32)
        self.images = np.zeros(0, dtype=np.int8)
        self.shifts = np.zeros((27, 3))
        self.history = np.zeros((0, 3))
        self.history_next = np.zeros((0, 3))
        self.x_ref = np.zeros((0, 3))
        self.ids_at_build = np.zeros(0, dtype=np.int64)
        self.chunk_bounds = np.zeros(2, dtype=np.int64)
        self.valid = False
        self._reverse = ()
        self._reverse_version = -1
        self.layout_version = 0
        """Bumped whenever the list's rows, reference positions or validity change (build,
        removal, permutation, invalidation, load): data derived from a build is keyed on it."""

    @property
    def n_pairs(self) -> int:
        return int(self.start[-1])

    def invalidate(self) -> None:
        """Force a rebuild at the next check (after a permutation, insertion or removal)."""
        self.valid = False
        self.layout_version += 1

    def needs_rebuild(self, x: np.ndarray, nchunks: int) -> bool:
        """True when the list is invalid or a particle moved more than skin/2 since the build."""
        if not self.valid or x.shape[0] != self.x_ref.shape[0]:
            return True
        if x.shape[0] == 0:
            return False
        m2 = _max_displacement2(x, self.x_ref, x.shape[0], nchunks).max()
        return not (m2 <= (0.5 * self.skin) ** 2)

    def _set_pairs(self, start, count, partners, images, history) -> None:
        """Install new packed arrays; the old spring buffer becomes the scratch
        ``history_next`` (reused when large enough)."""
        old = self.history
        self.start, self.count = start, count
        self.partners, self.images, self.history = partners, images, history
        self.history_next = _spring_slots(old, history.shape[0])
        self.layout_version += 1

    def build(self, x: np.ndarray, radius: np.ndarray, ids: np.ndarray, box_lo: np.ndarray,
              box_len: np.ndarray, periodic: np.ndarray, nchunks: int,
              skin: float | None = None) -> None:
        """Rebuild from positions x [m] (periodic axes already wrapped), keeping history by id.
        ``skin`` [m], when given, replaces the list's skin from this build on."""
        if skin is not None:
            if not skin > 0.0:
                raise ValueError(f"neighbor skin must be > 0 m, got {skin}")
            self.skin = float(skin)
        n = x.shape[0]
        # the runs pass the Domain's read-only arrays: the same types for every caller, so
        # the build compiles once
        box_lo, box_len, periodic = (read_only(a) for a in (box_lo, box_len, periodic))
        cutoff = 2.0 * float(radius.max()) + self.skin if n else self.skin
        for a in range(3):
            if n and periodic[a] and box_len[a] < 2.0 * cutoff:
                raise ValueError(
                    f"periodic box length along axis {'xyz'[a]} is {box_len[a]:.4g} m, below "
                    f"twice the neighbour cutoff (2 r_max + skin = {cutoff:.4g} m): enlarge the box")
        ncell = grid_shape(box_len, cutoff, n)
        cell_of, cell_start, sorted_index = bin_particles(x, n, box_lo, box_len, ncell)
        half_stencil = all(int(c) >= 3 or not bool(p) for c, p in zip(ncell, periodic))
        if half_stencil:
            spheres = np.empty((n, 4))
            _gather_spheres(x, radius, sorted_index, spheres)
            chunks = row_bounds(cell_start, ncell, nchunks)
        else:
            offsets = neighbor_cell_offsets(ncell, periodic)
        count = np.empty(n, dtype=np.int32)
        while True:
            # padded build rows, packed below and dropped (5 x capacity bytes per particle
            # that a run would otherwise hold between builds)
            rows_p = np.empty((n, self.capacity), dtype=np.int32)
            rows_i = np.empty((n, self.capacity), dtype=np.int8)
            if half_stencil:
                _build_half_rows(chunks, spheres, sorted_index, cell_start, ncell, periodic,
                                 box_len, HALF_STENCIL_ROWS, self.skin, rows_p, rows_i, count)
            else:
                _build_half_list(x, radius, n, self.skin, box_len, ncell, periodic, cell_of,
                                 cell_start, sorted_index, offsets, rows_p, rows_i, count)
            need = int(count.max()) if n else 0
            if need <= self.capacity:
                break
            self.overflows += 1
            self.capacity = max(int(need * GROWTH) + 1, self.capacity + 1)
        start = row_starts(count)
        m = int(start[-1])
        partners = np.empty(m, dtype=np.int32)
        images = np.empty(m, dtype=np.int8)
        # the springs go into the stale history_next buffer when it is large enough (no
        # allocation, no page faults); the packing writes every slot
        history = _spring_slots(self.history_next, m)
        old_ids = self.ids_at_build
        carry = old_ids.shape[0] > 0
        old_map = _index_by_id(old_ids, ids) if carry else _NO_IDS
        _pack_rows(start, rows_p, rows_i, partners, images, history, carry, ids, old_map,
                   old_ids, self.start, self.partners, self.history)
        self._set_pairs(start, count, partners, images, history)
        self.shifts = image_shifts(box_len)
        self.x_ref = x.copy()
        self.ids_at_build = ids.copy()
        self.chunk_bounds = balanced_bounds(count, nchunks, start)
        self.rebuilds += 1
        self.valid = True

    def remove(self, keep: np.ndarray, nchunks: int) -> None:
        """Drop the particles where ``keep`` is False from a valid list without a rebuild:
        the remaining pairs are still every pair within reach (a Verlet list of a subset is
        the subset's list), renumbered like :meth:`ParticleState.keep` (order preserved), with
        their springs."""
        keep = np.ascontiguousarray(keep, dtype=np.bool_)
        if not self.valid or keep.shape[0] != self.count.shape[0]:
            self.invalidate()
            return
        new_index = (np.cumsum(keep) - 1).astype(np.int64)
        kept = np.empty(keep.shape[0], dtype=np.int32)
        _kept_counts(keep, self.start, self.partners, kept)
        count = np.ascontiguousarray(kept[keep])
        start = row_starts(count)
        m = int(start[-1])
        partners = np.empty(m, dtype=np.int32)
        images = np.empty(m, dtype=np.int8)
        hist = np.empty((m, 3))
        _compact_rows(keep, new_index, self.start, self.partners, self.images, self.history,
                      start, partners, images, hist)
        self._set_pairs(start, count, partners, images, hist)
        self.x_ref = np.ascontiguousarray(self.x_ref[keep])
        self.ids_at_build = np.ascontiguousarray(self.ids_at_build[keep])
        self.chunk_bounds = balanced_bounds(count, nchunks, start)

    def permute(self, perm: np.ndarray, nchunks: int) -> None:
        """Follow a permutation of particle memory (new index k holds old index perm[k], as
        :meth:`ParticleState.permute`) without a rebuild: rows, partners, springs, reference
        positions and ids are renumbered, so the list stays exact and the rebuild schedule
        is the one the unpermuted run has. Afterwards an owner may have a higher index than
        its partner (until the next build, which restores owner < partner); the kernels do
        not depend on it. An invalid list stays invalid."""
        perm = np.ascontiguousarray(perm, dtype=np.int64)
        n = self.count.shape[0]
        if not self.valid or perm.shape[0] != n:
            self.invalidate()
            return
        inv = np.empty(n, dtype=np.int64)
        inv[perm] = np.arange(n)
        count = np.ascontiguousarray(self.count[perm])
        start = row_starts(count)
        m = self.n_pairs
        partners = np.empty_like(self.partners)
        images = np.empty_like(self.images)
        hist = _spring_slots(self.history_next, m)   # stale until the next pass: reused
        _permute_rows(perm, inv, self.start, self.partners, self.images, self.history,
                      start, partners, images, hist)
        self._set_pairs(start, count, partners, images, hist)
        self.x_ref = np.ascontiguousarray(self.x_ref[perm])
        self.ids_at_build = np.ascontiguousarray(self.ids_at_build[perm])
        self.chunk_bounds = balanced_bounds(count, nchunks, start)

    def owners(self) -> np.ndarray:
        """(m,) owner index of every slot."""
        return np.repeat(np.arange(self.count.shape[0]), self.count)

    def reverse_index(self) -> tuple:
        """(rev_start, rev_slot, slot_owner) of :func:`_reverse_slots` for the current rows,
        computed once per layout (:attr:`layout_version`): each particle's slots as a partner,
        for searches that walk the half list in both directions (the multirate closure)."""
        if self._reverse_version != self.layout_version:
            n = self.count.shape[0]
            self._reverse = _reverse_slots(self.start, self.partners, n)
            self._reverse_version = self.layout_version
        return self._reverse

    def commit_history(self) -> None:
        """Make the springs written by the last force evaluation the current ones (swap)."""
        self.history, self.history_next = self.history_next, self.history

    def pairs(self) -> np.ndarray:
        """All listed pairs as an (m, 2) array of indices (owner, partner), for tests and
        analysis (owner < partner except after :meth:`permute`)."""
        if not self.n_pairs:
            return np.zeros((0, 2), np.int64)
        return np.stack([self.owners(), self.partners.astype(np.int64)], axis=1)

    # -- checkpoint ------------------------------------------------------------------------------
    ARRAYS = ("partners", "images", "count", "history", "x_ref", "ids_at_build", "chunk_bounds")

    def state_dict(self) -> dict:
        """The list completely (the order of its pairs fixes the order in which forces are
        summed): the packed arrays, and capacity, skin, counters, valid flag."""
        d = {name: np.ascontiguousarray(getattr(self, name)) for name in self.ARRAYS}
        d.update(capacity=int(self.capacity), skin=float(self.skin), rebuilds=int(self.rebuilds),
                 overflows=int(self.overflows), valid=bool(self.valid))
        return d

    @staticmethod
    def _packed(d: dict) -> dict:
        """``d`` with padded rows (a checkpoint of the padded layout) converted to packed."""
        if np.asarray(d["partners"]).ndim != 2:
            return d
        d = dict(d)
        count = np.asarray(d["count"])
        d["partners"], d["images"], d["history"] = packed_from_rows(
            count, d["partners"], d["images"], d["history"])
        return d

    def check_state_dict(self, d: dict, n: int, where: str = "neighbors") -> str | None:
        """Why ``d`` cannot be loaded for ``n`` particles; None if it can."""
        for key in self.ARRAYS + ("capacity", "skin", "rebuilds", "overflows", "valid"):
            if key not in d:
                return f"missing dataset '{where}/{key}'"
        count = np.asarray(d["count"])
        p = np.asarray(d["partners"])
        rows = count.shape[0]
        if (count.ndim != 1 or np.asarray(d["x_ref"]).shape != (rows, 3)
                or np.asarray(d["ids_at_build"]).shape != (rows,)):
            return "the neighbour-list arrays have inconsistent shapes"
        if p.ndim == 2 and (p.shape[0] != rows or np.asarray(d["images"]).shape != p.shape
                            or np.asarray(d["history"]).shape != p.shape + (3,)
                            or (rows and int(count.max()) > p.shape[1])):
            return "the neighbour-list arrays have inconsistent shapes"
        if rows and int(count.min()) < 0:
            return f"'{where}/count' holds negative pair counts"
        d = self._packed(d)
        m = int(count.sum())
        if (np.asarray(d["partners"]).shape != (m,) or np.asarray(d["images"]).shape != (m,)
                or np.asarray(d["history"]).shape != (m, 3)):
            return "the neighbour-list arrays have inconsistent shapes"
        if not (float(d["skin"]) > 0):
            return f"'{where}/skin' must be > 0, got {d['skin']}"
        if not np.all(np.isfinite(d["history"])) or not np.all(np.isfinite(d["x_ref"])):
            return f"'{where}' holds non-finite springs or reference positions"
        if bool(d["valid"]):
            if rows != n:
                return f"the neighbour list does not match the {n} particles"
            partners = np.asarray(d["partners"])
            if m and (partners.min() < 0 or partners.max() >= n):
                return f"'{where}/partners' holds indices outside the {n} particles"
        return None

    def load_state_dict(self, d: dict, box_len: np.ndarray) -> None:
        """Inverse of :meth:`state_dict` (``d`` checked by :meth:`check_state_dict`; padded
        rows of an older checkpoint are packed); ``box_len`` [m] gives the periodic image
        shifts."""
        d = self._packed(d)
        self.count = np.ascontiguousarray(d["count"], dtype=np.int32)
        self.start = row_starts(self.count)
        self.partners = np.ascontiguousarray(d["partners"], dtype=np.int32)
        self.images = np.ascontiguousarray(d["images"], dtype=np.int8)
        self.shifts = image_shifts(box_len)
        self.history = np.array(d["history"], dtype=np.float64, order="C")
        self.history_next = np.zeros_like(self.history)
        self.x_ref = np.ascontiguousarray(d["x_ref"], dtype=np.float64)
        self.ids_at_build = np.ascontiguousarray(d["ids_at_build"], dtype=np.int64)
        self.chunk_bounds = np.ascontiguousarray(d["chunk_bounds"], dtype=np.int64)
        self.capacity = int(d["capacity"])
        self.skin = float(d["skin"])
        self.rebuilds = int(d["rebuilds"])
        self.overflows = int(d["overflows"])
        self.valid = bool(d["valid"])
        self.layout_version += 1

    def nbytes(self) -> int:
        """Bytes held between steps: packed arrays and spring buffers (their full
        allocations), reference positions and ids (the build's padded rows are temporary)."""
        held = [_allocation(a).nbytes for a in (self.partners, self.images, self.history,
                                                 self.history_next)]
        return (self.start.nbytes + self.count.nbytes + sum(held) + self.x_ref.nbytes
                + self.ids_at_build.nbytes)
