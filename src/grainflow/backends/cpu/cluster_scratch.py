"""The gathered copies that the one-region multirate sub-steps work on
(:mod:`grainflow.backends.cpu.cluster_launchers`): each chunk copies its clusters' rows (and
their active pairs) into contiguous arrays, steps them there and writes them back.

Why: the active particles of a coarse step lie scattered through the particle arrays (a few
per cent of them on a cooling gas), so a sub-step over them in place touches a cache line of
each of a dozen arrays per particle; the gathered rows of a chunk fit in its core's cache for
all its sub-steps. 25 sub-steps of 727 active particles of the N = 1e4 cooling gas at
omega_c t_c = 0.04 took 612 us gathered against 1379 us in place (2 threads, bitwise the same
result; a prototype that gathered with numpy, the copy not counted; in whole runs the
sub-steps' share fell from 42-48 % to 33-35 %: docs/adaptive.md, eighteenth session).

The arrays are kept between coarse steps and grown (by :data:`GROWTH`) when an active set or
its pair count outgrows them: memory in proportion to the largest active set, not to n.
"""

from __future__ import annotations

import numpy as np

from ...forces.registry import PER_PARTICLE_SLOTS
from ...kernels.records import EVERY_OWNER, EVERY_PARTICLE, XREF, block_shift

GROWTH = 1.5
"""Factor by which the gathered arrays grow past the size first needed."""


class ClusterScratch:
    """The gathered records of the one-region sub-steps for ``threads`` chunks."""

    def __init__(self, threads: int):
        self.threads = int(threads)
        self._arrays: dict[str, np.ndarray] = {}
        self._acc = None

    def _array(self, name: str, rows: int, tail: tuple, dtype) -> np.ndarray:
        """The kept array ``name`` with at least ``rows`` rows of shape ``tail`` and dtype
        ``dtype`` (reallocated, zeroed, if it has fewer rows or another layout)."""
        a = self._arrays.get(name)
        if a is None or a.shape[0] < rows or a.shape[1:] != tail or a.dtype != dtype:
            a = np.zeros((int(rows * GROWTH) + 1,) + tail, dtype=dtype)
            self._arrays[name] = a
        return a

    def _like(self, name: str, rows: int, model: np.ndarray) -> np.ndarray:
        return self._array(name, rows, model.shape[1:], model.dtype)

    def position(self, n: int) -> np.ndarray:
        """(n,) int64 scratch of :func:`~grainflow.backends.cpu.cluster_launchers.
        cluster_partition` (each active particle's gathered row)."""
        return self._array("position", n, (), np.int64)

    def partition(self, m: int) -> tuple:
        """(order (m,) int64, cuts (threads + 1,) int64): the outputs of
        :func:`~grainflow.backends.cpu.cluster_launchers.cluster_partition` for an active set
        of m particles (kept: no allocation per coarse step)."""
        return (self._array("order", m, (), np.int64)[:m],
                self._array("cuts", self.threads + 1, (), np.int64)[:self.threads + 1])

    def local_start(self, m: int) -> np.ndarray:
        """(m + 1,) int64: the gathered list's row starts (the partition writes them)."""
        return self._array("local_start", m + 1, (), np.int64)

    def records(self, system, kin, props, terms, bounds, variant, order, cuts, position,
                local_start) -> tuple:
        """The gathered records for the active set dealt as ``order`` / ``cuts`` (the
        partition's outputs, with ``position`` and ``local_start``): (lpairs, lkin, lprops,
        lterms, lhist, lwall, lacc, lloads, lbounds, gmap), the layouts of
        :mod:`grainflow.kernels.records`."""
        nl = system.neighbors
        wall_hist = system.state.arrays["wall_history"]
        m = order.shape[0]
        slots = int(local_start[m])
        lpairs = (cuts, self._like("partners", slots, nl.partners),
                  self._like("images", slots, nl.images), local_start, nl.shifts,
                  EVERY_PARTICLE, variant, EVERY_OWNER)
        lkin = tuple(self._like(f"kin{k}", m, a) for k, a in enumerate(kin))
        lprops = tuple(self._like(f"props{k}", m, a) for k, a in enumerate(props))
        lterms = tuple(self._like(f"terms{k}", m, a)
                       if k in PER_PARTICLE_SLOTS and a.shape[0] != 0 else a
                       for k, a in enumerate(terms))
        lhist = self._like("hist", slots, nl.history)
        lwall = self._like("wall", m, wall_hist)
        lloads = (self._like("force", m, kin[0]), self._like("torque", m, kin[0]))
        lbounds = tuple(self._like("xref", m, a) if k == XREF else a
                        for k, a in enumerate(bounds))
        if self._acc is None or self._acc[0].shape[1] < m:
            # zero on entry; the sub-steps' particle passes clear every row they read
            rows = int(m * GROWTH) + 1
            self._acc = (np.zeros((self.threads, rows, 6)),
                              np.zeros(self.threads, dtype=np.int64),
                              np.array([block_shift(rows)], dtype=np.int64))
        gmap = (order, position, self._array("slot", slots, (), np.int64),
                self._index(m))
        return (lpairs, lkin, lprops, lterms, lhist, lwall, self._acc, lloads, lbounds,
                gmap)

    def _index(self, m: int) -> np.ndarray:
        a = self._arrays.get("index")
        if a is None or a.shape[0] < m:
            a = np.arange(int(m * GROWTH) + 1, dtype=np.int64)
            self._arrays["index"] = a
        return a

    def clear(self) -> None:
        """Zero the gathered accumulator (after an interrupted sub-step run)."""
        if self._acc is not None:
            self._acc[0][...] = 0.0
            self._acc[1][...] = 0
