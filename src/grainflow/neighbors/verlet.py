"""Verlet (half) neighbour list with skin, automatic capacity growth and contact history.

The list is explicit state (DESIGN.md practice 3): reference positions, skin, per-particle
capacity with an overflow check, a rebuild counter. Pairs (i, j) are stored once, built with
i < j in array order (a permutation without rebuild, :meth:`NeighborList.permute`, may leave
i > j until the next build), as ``partners[i, k] = j`` for k < ``count[i]``; slot (i, k) also holds the
tangential spring of that pair, seen from i. A pair is listed when its centre distance is below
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

from ..jit import body, cpu_launcher
from .cell_grid import bin_particles, grid_shape, neighbor_cell_offsets

INITIAL_CAPACITY = 8
GROWTH = 1.5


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
    for i in prange(n):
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
            q2 = c[2] + s2
            w2 = 0
            if q2 < 0 or q2 >= nz:
                if not periodic[2]:
                    continue
                w2 = -1 if q2 < 0 else 1
                q2 -= w2 * nz
            for a1 in range(3):
                s1 = offsets[1, a1]
                if s1 == 99:
                    continue
                q1 = c[1] + s1
                w1 = 0
                if q1 < 0 or q1 >= ny:
                    if not periodic[1]:
                        continue
                    w1 = -1 if q1 < 0 else 1
                    q1 -= w1 * ny
                for a0 in range(3):
                    s0 = offsets[0, a0]
                    if s0 == 99:
                        continue
                    q0 = c[0] + s0
                    w0 = 0
                    if q0 < 0 or q0 >= nx:
                        if not periodic[0]:
                            continue
                        w0 = -1 if q0 < 0 else 1
                        q0 -= w0 * nx
                    cell = (q2 * ny + q1) * nx + q0
                    for s in range(cell_start[cell], cell_start[cell + 1]):
                        j = sorted_index[s]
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


HALF_STENCIL = np.array([(0, 0, 0)] + [(dx, dy, dz) for dz in (-1, 0, 1) for dy in (-1, 0, 1)
                                          for dx in (-1, 0, 1)
                                          if dz > 0 or (dz == 0 and (dy > 0 or (dy == 0 and dx > 0)))],
                        dtype=np.int64)
"""The own cell and the 13 'forward' neighbour cells: every pair of cells is visited once."""


@cpu_launcher
def _build_half_stencil(x, radius, n, skin, box_len, ncell, periodic, cell_of, cell_start,
                        sorted_index, stencil, partners, images, count):
    """Like :func:`_build_half_list`, visiting only the own cell (partners j > i) and the 13
    forward cells (all partners), so each pair is found once from the owner's side. Needs at
    least 3 cells along every periodic axis. Image codes as in :func:`_build_half_list`."""
    cap = partners.shape[1]
    nx = ncell[0]
    ny = ncell[1]
    nz = ncell[2]
    for i in prange(n):
        ci = cell_of[i]
        c0 = ci % nx
        c1 = (ci // nx) % ny
        c2 = ci // (nx * ny)
        xi = x[i, 0]
        yi = x[i, 1]
        zi = x[i, 2]
        reach_i = radius[i] + skin
        k = 0
        for s_ in range(stencil.shape[0]):
            q0 = c0 + stencil[s_, 0]
            q1 = c1 + stencil[s_, 1]
            q2 = c2 + stencil[s_, 2]
            w0 = 0
            w1 = 0
            w2 = 0
            if q0 < 0 or q0 >= nx:
                if not periodic[0]:
                    continue
                w0 = -1 if q0 < 0 else 1
                q0 -= w0 * nx
            if q1 < 0 or q1 >= ny:
                if not periodic[1]:
                    continue
                w1 = -1 if q1 < 0 else 1
                q1 -= w1 * ny
            if q2 < 0 or q2 >= nz:
                if not periodic[2]:
                    continue
                w2 = -1 if q2 < 0 else 1
                q2 -= w2 * nz
            cell = (q2 * ny + q1) * nx + q0
            sx = w0 * box_len[0]
            sy = w1 * box_len[1]
            sz = w2 * box_len[2]
            code = (w0 + 1) + 3 * (w1 + 1) + 9 * (w2 + 1)
            own = s_ == 0
            for s in range(cell_start[cell], cell_start[cell + 1]):
                j = sorted_index[s]
                if own and j <= i:
                    continue
                dx = x[j, 0] + sx - xi
                dy = x[j, 1] + sy - yi
                dz = x[j, 2] + sz - zi
                cut = reach_i + radius[j]
                if dx * dx + dy * dy + dz * dz < cut * cut:
                    if k < cap:
                        partners[i, k] = j
                        images[i, k] = code
                    k += 1
        count[i] = k


@body
def _nearest_image(d, length, periodic):
    """Integer number of box lengths to add to a separation d [m] for its minimum image."""
    if not periodic:
        return 0
    return -int(math.floor(d / length + 0.5))


def image_shifts(box_len: np.ndarray) -> np.ndarray:
    """(27, 3) table of the periodic shifts [m] that image code (sx+1)+3(sy+1)+9(sz+1) adds."""
    out = np.zeros((27, 3))
    for code in range(27):
        out[code] = (np.array([code % 3, (code // 3) % 3, code // 9]) - 1) * box_len
    return out


@cpu_launcher
def _transfer_history(n, ids, partners, count, hist, old_index_of_id, old_ids, old_partners,
                      old_count, old_hist):
    n_old_map = old_index_of_id.shape[0]
    for i in prange(n):
        pi = ids[i]
        io = old_index_of_id[pi] if pi < n_old_map else -1
        for k in range(count[i]):
            pj = ids[partners[i, k]]
            hist[i, k, 0] = 0.0
            hist[i, k, 1] = 0.0
            hist[i, k, 2] = 0.0
            found = False
            if io >= 0:
                for q in range(old_count[io]):
                    if old_ids[old_partners[io, q]] == pj:
                        for a in range(3):
                            hist[i, k, a] = old_hist[io, q, a]
                        found = True
                        break
            if not found:
                jo = old_index_of_id[pj] if pj < n_old_map else -1
                if jo >= 0:
                    for q in range(old_count[jo]):
                        if old_ids[old_partners[jo, q]] == pi:
                            for a in range(3):
                                hist[i, k, a] = -old_hist[jo, q, a]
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
def _compact_rows(keep, new_index, partners, images, count, hist, out_partners, out_images,
                  out_count, out_hist):
    """Rows and pairs of the kept particles, renumbered by ``new_index`` (order preserved)."""
    for i in prange(keep.shape[0]):
        if not keep[i]:
            continue
        r = new_index[i]
        k2 = 0
        for k in range(count[i]):
            j = partners[i, k]
            if keep[j]:
                out_partners[r, k2] = new_index[j]
                out_images[r, k2] = images[i, k]
                out_hist[r, k2, 0] = hist[i, k, 0]
                out_hist[r, k2, 1] = hist[i, k, 1]
                out_hist[r, k2, 2] = hist[i, k, 2]
                k2 += 1
        out_count[r] = k2


@cpu_launcher
def _permute_rows(perm, inv, partners, images, count, hist, out_partners, out_images,
                  out_count, out_hist):
    """Row k of the output is old row perm[k], its partners renumbered by ``inv`` (the inverse
    permutation); slot order, image codes and springs unchanged."""
    for k in prange(perm.shape[0]):
        i = perm[k]
        c = count[i]
        out_count[k] = c
        for s in range(c):
            out_partners[k, s] = inv[partners[i, s]]
            out_images[k, s] = images[i, s]
            out_hist[k, s, 0] = hist[i, s, 0]
            out_hist[k, s, 1] = hist[i, s, 1]
            out_hist[k, s, 2] = hist[i, s, 2]


def balanced_bounds(count: np.ndarray, nchunks: int) -> np.ndarray:
    """Chunk boundaries over particle indices with about equal numbers of pairs per chunk."""
    n = count.shape[0]
    if n == 0:
        return np.zeros(nchunks + 1, dtype=np.int64)
    work = np.cumsum(count.astype(np.int64) + 1)
    targets = work[-1] * np.arange(1, nchunks) / nchunks
    inner = np.searchsorted(work, targets, side="left") + 1
    return np.concatenate([[0], np.minimum(inner, n), [n]]).astype(np.int64)


class NeighborList:
    """Half Verlet list of particle pairs within r_i + r_j + skin, with per-pair history.

    Attributes: ``partners`` [n, capacity] (int32), ``images`` [n, capacity] (int8 periodic
    image code of the partner, constant between builds since positions are wrapped only at a
    build), ``shifts`` [27, 3] (the shift [m] of each code), ``count`` [n], ``history`` [n, capacity, 3]
    (tangential springs [m]), ``x_ref`` [n, 3] positions at the last build [m], ``rebuilds``
    (builds so far), ``capacity`` (slots per particle, grows on overflow), ``overflows``.
    """

    def __init__(self, skin: float, capacity: int = INITIAL_CAPACITY):
        if not skin > 0.0:
            raise ValueError(f"neighbor skin must be > 0 m, got {skin}")
        self.skin = float(skin)
        self.capacity = int(capacity)
        self.rebuilds = 0
        self.overflows = 0
        self.partners = np.zeros((0, self.capacity), dtype=np.int32)
        self.images = np.zeros((0, self.capacity), dtype=np.int8)
        self.shifts = np.zeros((27, 3))
        self.count = np.zeros(0, dtype=np.int32)
        self.history = np.zeros((0, self.capacity, 3))
        self.history_next = np.zeros((0, self.capacity, 3))
        self.x_ref = np.zeros((0, 3))
        self.ids_at_build = np.zeros(0, dtype=np.int64)
        self.chunk_bounds = np.zeros(2, dtype=np.int64)
        self.valid = False

    def invalidate(self) -> None:
        """Force a rebuild at the next check (after a permutation, insertion or removal)."""
        self.valid = False

    def needs_rebuild(self, x: np.ndarray, nchunks: int) -> bool:
        """True when the list is invalid or a particle moved more than skin/2 since the build."""
        if not self.valid or x.shape[0] != self.x_ref.shape[0]:
            return True
        if x.shape[0] == 0:
            return False
        m2 = _max_displacement2(x, self.x_ref, x.shape[0], nchunks).max()
        return not (m2 <= (0.5 * self.skin) ** 2)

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
        cutoff = 2.0 * float(radius.max()) + self.skin if n else self.skin
        for a in range(3):
            if n and periodic[a] and box_len[a] < 2.0 * cutoff:
                raise ValueError(
                    f"periodic box length along axis {'xyz'[a]} is {box_len[a]:.4g} m, below "
                    f"twice the neighbour cutoff (2 r_max + skin = {cutoff:.4g} m): enlarge the box")
        ncell = grid_shape(box_len, cutoff, n)
        cell_of, cell_start, sorted_index = bin_particles(x, n, box_lo, box_len, ncell)
        offsets = neighbor_cell_offsets(ncell, periodic)
        half_stencil = bool(np.all((ncell >= 3) | ~np.asarray(periodic, dtype=bool)))
        while True:
            partners = np.empty((n, self.capacity), dtype=np.int32)
            images = np.empty((n, self.capacity), dtype=np.int8)
            count = np.empty(n, dtype=np.int32)
            if half_stencil:
                _build_half_stencil(x, radius, n, self.skin, box_len, ncell, periodic, cell_of,
                                    cell_start, sorted_index, HALF_STENCIL, partners, images,
                                    count)
            else:
                _build_half_list(x, radius, n, self.skin, box_len, ncell, periodic, cell_of,
                                 cell_start, sorted_index, offsets, partners, images, count)
            need = int(count.max()) if n else 0
            if need <= self.capacity:
                break
            self.overflows += 1
            self.capacity = max(int(need * GROWTH) + 1, self.capacity + 1)
        shape = (n, self.capacity, 3)
        # the springs go into the stale history_next buffer (no allocation, no page faults);
        # the transfer writes every listed slot, the pair pass every slot it uses; partners
        # and images are left uninitialised beyond count (nothing reads there)
        history = self.history_next if self.history_next.shape == shape else np.empty(shape)
        if self.ids_at_build.shape[0]:
            old_ids = self.ids_at_build
            old_map = np.full(int(max(old_ids.max(), ids.max() if n else 0)) + 1, -1, np.int64)
            old_map[old_ids] = np.arange(old_ids.shape[0])
            _transfer_history(n, ids, partners, count, history, old_map, old_ids,
                              self.partners, self.count, self.history)
        else:
            history[:] = 0.0
        old_history = self.history
        self.partners, self.images, self.count, self.history = partners, images, count, history
        self.shifts = image_shifts(box_len)
        self.history_next = old_history if old_history.shape == shape else np.empty(shape)
        self.x_ref = x.copy()
        self.ids_at_build = ids.copy()
        self.chunk_bounds = balanced_bounds(count, nchunks)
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
        n_new = int(keep.sum())
        new_index = (np.cumsum(keep) - 1).astype(np.int64)
        partners = np.zeros((n_new, self.capacity), dtype=self.partners.dtype)
        images = np.zeros((n_new, self.capacity), dtype=self.images.dtype)
        count = np.zeros(n_new, dtype=self.count.dtype)
        hist = np.zeros((n_new, self.capacity, 3))
        _compact_rows(keep, new_index, self.partners, self.images, self.count, self.history,
                      partners, images, count, hist)
        self.partners, self.images, self.count, self.history = partners, images, count, hist
        self.history_next = np.zeros_like(hist)
        self.x_ref = np.ascontiguousarray(self.x_ref[keep])
        self.ids_at_build = np.ascontiguousarray(self.ids_at_build[keep])
        self.chunk_bounds = balanced_bounds(count, nchunks)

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
        partners = np.empty_like(self.partners)
        images = np.empty_like(self.images)
        count = np.empty_like(self.count)
        hist = (self.history_next if self.history_next.shape == self.history.shape
                else np.empty_like(self.history))   # history_next is stale until the next pass
        _permute_rows(perm, inv, self.partners, self.images, self.count, self.history,
                      partners, images, count, hist)
        self.history_next = self.history
        self.partners, self.images, self.count, self.history = partners, images, count, hist
        self.x_ref = np.ascontiguousarray(self.x_ref[perm])
        self.ids_at_build = np.ascontiguousarray(self.ids_at_build[perm])
        self.chunk_bounds = balanced_bounds(count, nchunks)

    def slots_in_use(self) -> np.ndarray:
        """(n, capacity) bool: slot k of row i is listed (k < count[i]); the others hold
        undefined values (buffers are reused without clearing)."""
        return np.arange(self.partners.shape[1])[None, :] < self.count[:, None]

    def commit_history(self) -> None:
        """Make the springs written by the last force evaluation the current ones (swap)."""
        self.history, self.history_next = self.history_next, self.history

    def pairs(self) -> np.ndarray:
        """All listed pairs as an (m, 2) array of indices (owner, partner), for tests and
        analysis (owner < partner except after :meth:`permute`)."""
        rows = np.repeat(np.arange(self.count.shape[0]), self.count)
        cols = np.concatenate([self.partners[i, :c] for i, c in enumerate(self.count)]) \
            if self.count.shape[0] else np.zeros(0, np.int64)
        return np.stack([rows, cols.astype(np.int64)], axis=1) if rows.size else np.zeros((0, 2), np.int64)

    # -- checkpoint ------------------------------------------------------------------------------
    ARRAYS = ("partners", "images", "count", "history", "x_ref", "ids_at_build", "chunk_bounds")

    def state_dict(self) -> dict:
        """The list completely (the order of its pairs fixes the order in which forces are
        summed): arrays, with the unlisted slots written as zero (they hold undefined values),
        and capacity, skin, counters, valid flag."""
        used = self.slots_in_use()
        d = {}
        for name in self.ARRAYS:
            arr = getattr(self, name)
            if name in ("partners", "images", "history"):
                mask = used if arr.ndim == 2 else used[:, :, None]
                arr = np.where(mask, arr, 0).astype(arr.dtype)
            d[name] = arr
        d.update(capacity=int(self.capacity), skin=float(self.skin), rebuilds=int(self.rebuilds),
                 overflows=int(self.overflows), valid=bool(self.valid))
        return d

    def check_state_dict(self, d: dict, n: int, where: str = "neighbors") -> str | None:
        """Why ``d`` cannot be loaded for ``n`` particles; None if it can."""
        for key in self.ARRAYS + ("capacity", "skin", "rebuilds", "overflows", "valid"):
            if key not in d:
                return f"missing dataset '{where}/{key}'"
        m = np.asarray(d["partners"]).shape[0]
        cap = int(d["capacity"])
        p = np.asarray(d["partners"])
        if (p.ndim != 2 or p.shape[1] != cap or np.asarray(d["images"]).shape != p.shape
                or np.asarray(d["history"]).shape != (m, cap, 3)
                or np.asarray(d["count"]).shape != (m,) or np.asarray(d["x_ref"]).shape != (m, 3)
                or np.asarray(d["ids_at_build"]).shape != (m,)):
            return "the neighbour-list arrays have inconsistent shapes"
        if not (float(d["skin"]) > 0):
            return f"'{where}/skin' must be > 0, got {d['skin']}"
        if not np.all(np.isfinite(d["history"])) or not np.all(np.isfinite(d["x_ref"])):
            return f"'{where}' holds non-finite springs or reference positions"
        if bool(d["valid"]):
            count = np.asarray(d["count"])
            if m != n or (n and (int(count.max()) > cap or int(count.min()) < 0)):
                return f"the neighbour list does not match the {n} particles"
            used = np.arange(cap)[None, :] < count[:, None]
            if n and (p[used].min(initial=0) < 0 or p[used].max(initial=0) >= n):
                return f"'{where}/partners' holds indices outside the {n} particles"
        return None

    def load_state_dict(self, d: dict, box_len: np.ndarray) -> None:
        """Inverse of :meth:`state_dict` (``d`` checked by :meth:`check_state_dict`);
        ``box_len`` [m] gives the periodic image shifts."""
        self.partners = np.ascontiguousarray(d["partners"], dtype=np.int32)
        self.images = np.ascontiguousarray(d["images"], dtype=np.int8)
        self.shifts = image_shifts(box_len)
        self.count = np.ascontiguousarray(d["count"], dtype=np.int32)
        self.history = np.ascontiguousarray(d["history"], dtype=np.float64)
        self.history_next = np.zeros_like(self.history)
        self.x_ref = np.ascontiguousarray(d["x_ref"], dtype=np.float64)
        self.ids_at_build = np.ascontiguousarray(d["ids_at_build"], dtype=np.int64)
        self.chunk_bounds = np.ascontiguousarray(d["chunk_bounds"], dtype=np.int64)
        self.capacity = int(d["capacity"])
        self.skin = float(d["skin"])
        self.rebuilds = int(d["rebuilds"])
        self.overflows = int(d["overflows"])
        self.valid = bool(d["valid"])

    def nbytes(self) -> int:
        return (self.partners.nbytes + self.images.nbytes + self.count.nbytes + 2 * self.history.nbytes
                + self.x_ref.nbytes + self.ids_at_build.nbytes)
