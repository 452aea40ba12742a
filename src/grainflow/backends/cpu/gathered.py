"""The active set of a multirate coarse step gathered into contiguous arrays for its sub-steps.

A multirate sub-step visits only the active particles (a few per cent of them in a dilute
gas), which lie scattered through particle memory: in place, each active owner's state,
properties, springs and accumulator rows sit in cache lines of their own, and on the N = 1e4
cooling gas the masked pair pass cost 40 ns per active owner against 7 ns per owner of a full
pass (docs/adaptive.md, "Sixteenth session"). So the backend copies the active particles' rows
(kinematics, properties, list reference, wall springs and reach masks, the fluid's frozen
coefficients and impulse) and the pairs of two active particles (partners renumbered, image
codes, springs, the slot each came from) into contiguous scratch, runs the same sub-step
launcher on the copy (a mask of ones and owners 0 .. na - 1: the same types, so nothing is
compiled again), and writes back what the sub-steps change: the kinematics, the loads, the
wall springs, the fluid impulse and the pair springs.

Measured (docs/adaptive.md, "Sixteenth session"): on 2 threads no faster than in place (0.98x
and 1.02x at omega_c t_c = 0.04, 0.92x at 0.005, N = 1e4; 1.22x and 1.20x on 1 thread at 0.04),
so the backend runs the sub-steps in place by default and this copy is an option.

The copy keeps every sum in its order: a compact owner falls in the chunk its particle falls in
in place (the list's chunk bounds cut the sorted active indices the same way), its slots keep
their order, and the particle pass's chunks over the active set are the same; so the
sub-steps' results are bitwise those of the in-place sub-steps
(tests/unit/test_multirate.py).
"""

from __future__ import annotations

import numpy as np

from ...jit import cpu_serial


@cpu_serial
def gather_active(idx, local, start, partners, images, hist, kin, props, x_ref, wall_hist,
                  wall_reach, fluid, kin_c, props_c, x_ref_c, wall_hist_c, wall_reach_c,
                  fluid_c, start_c, partners_c, images_c, hist_c, slot_of):
    """Copy the rows of the active particles ``idx`` (sorted int64) into the compact arrays
    (``*_c``: row k holds particle idx[k]) and the pairs of two active particles into the
    compact CSR list (``start_c``, ``partners_c`` renumbered to rows, ``images_c``,
    ``hist_c``; ``slot_of[t]`` the list slot of compact slot t), owners and slots in list
    order. ``local`` (n,) int64 must hold -1 everywhere (it does again on return). ``kin`` /
    ``kin_c`` (x, v, omega), ``props`` / ``props_c`` (radius, mass, inertia, type),
    ``fluid`` / ``fluid_c`` (B, C, impulse) or empty arrays, ``wall_reach`` empty without
    walls. Returns the number of compact pairs."""
    na = idx.shape[0]
    for k in range(na):
        local[idx[k]] = k
    x, v, w = kin
    xc, vc, wc = kin_c
    radius, mass, inertia, ptype = props
    rc, mc, ic, tc = props_c
    coef, force, impulse = fluid
    coef_c, force_c, impulse_c = fluid_c
    has_reach = wall_reach.shape[0] > 0
    has_fluid = coef.shape[0] > 0
    nw = wall_hist.shape[1]
    t = 0
    start_c[0] = 0
    for k in range(na):
        i = idx[k]
        for a in range(3):
            xc[k, a] = x[i, a]
            vc[k, a] = v[i, a]
            wc[k, a] = w[i, a]
            x_ref_c[k, a] = x_ref[i, a]
        rc[k] = radius[i]
        mc[k] = mass[i]
        ic[k] = inertia[i]
        tc[k] = ptype[i]
        for q in range(nw):
            for a in range(3):
                wall_hist_c[k, q, a] = wall_hist[i, q, a]
        if has_reach:
            wall_reach_c[k] = wall_reach[i]
        if has_fluid:
            coef_c[k] = coef[i]
            for a in range(3):
                force_c[k, a] = force[i, a]
                impulse_c[k, a] = impulse[i, a]
        for s in range(start[i], start[i + 1]):
            j = local[partners[s]]
            if j >= 0:
                partners_c[t] = j
                images_c[t] = images[s]
                hist_c[t, 0] = hist[s, 0]
                hist_c[t, 1] = hist[s, 1]
                hist_c[t, 2] = hist[s, 2]
                slot_of[t] = s
                t += 1
        start_c[k + 1] = t
    for k in range(na):
        local[idx[k]] = -1
    return t


@cpu_serial
def scatter_active(idx, kin_c, kin, loads_c, loads, wall_hist_c, wall_hist, impulse_c,
                   impulse, hist_c, hist, slot_of, m_c):
    """Write back what the sub-steps changed: the kinematics and loads of rows k to particles
    idx[k], their wall springs and fluid impulse (empty arrays: none), and the springs of the
    ``m_c`` compact slots to their list slots ``slot_of``."""
    x, v, w = kin
    xc, vc, wc = kin_c
    f, tq = loads
    fc, tqc = loads_c
    nw = wall_hist.shape[1]
    has_fluid = impulse_c.shape[0] > 0
    for k in range(idx.shape[0]):
        i = idx[k]
        for a in range(3):
            x[i, a] = xc[k, a]
            v[i, a] = vc[k, a]
            w[i, a] = wc[k, a]
            f[i, a] = fc[k, a]
            tq[i, a] = tqc[k, a]
        for q in range(nw):
            for a in range(3):
                wall_hist[i, q, a] = wall_hist_c[k, q, a]
        if has_fluid:
            for a in range(3):
                impulse[i, a] = impulse_c[k, a]
    for t in range(m_c):
        s = slot_of[t]
        hist[s, 0] = hist_c[t, 0]
        hist[s, 1] = hist_c[t, 1]
        hist[s, 2] = hist_c[t, 2]


class GatheredScratch:
    """The compact arrays of :func:`gather_active`, reused across coarse steps and grown by
    half again when a larger active set or pair count needs more (first-axis views of the
    allocations: C-contiguous, the launchers' types)."""

    GROWTH = 1.5

    def __init__(self):
        self.rows = -1
        self.slots = -1
        self.threads = -1
        self.walls = -1
        self.local = np.zeros(0, dtype=np.int64)

    def ensure(self, n: int, na: int, m: int, nw: int, threads: int, fluid: bool) -> None:
        """Room for ``na`` rows, ``m`` pair slots, ``nw`` walls, ``threads`` accumulator
        buffers, and the id map for ``n`` particles."""
        if self.local.shape[0] != n:
            self.local = np.full(n, -1, dtype=np.int64)
        if na > self.rows or nw != self.walls or threads != self.threads:
            cap = max(int(na * self.GROWTH) + 1, 16)
            self.rows, self.walls, self.threads = cap, nw, threads
            self._x = np.empty((cap, 3))
            self._v = np.empty((cap, 3))
            self._w = np.empty((cap, 3))
            self._x_ref = np.empty((cap, 3))
            self._force = np.empty((cap, 3))
            self._torque = np.empty((cap, 3))
            self._radius = np.empty(cap)
            self._mass = np.empty(cap)
            self._inertia = np.empty(cap)
            self._type = np.empty(cap, dtype=np.int32)
            self._wall_hist = np.empty((cap, nw, 3))
            self._wall_reach = np.empty(cap, dtype=np.int64)
            self._coef = np.empty(cap)
            self._fluid_force = np.empty((cap, 3))
            self._impulse = np.empty((cap, 3))
            self._acc = np.zeros(threads * cap * 6)
            self._start = np.empty(cap + 1, dtype=np.int64)
        if m > self.slots:
            cap = max(int(m * self.GROWTH) + 1, 16)
            self.slots = cap
            self._partners = np.empty(cap, dtype=np.int32)
            self._images = np.empty(cap, dtype=np.int8)
            self._hist = np.empty((cap, 3))
            self._slot_of = np.empty(cap, dtype=np.int64)
        self.fluid = fluid

    def views(self, na: int) -> dict:
        """The compact arrays for ``na`` rows (the accumulator zeroed: a pair pass adds into
        zeros)."""
        acc = self._acc[: self.threads * na * 6].reshape(self.threads, na, 6)
        acc[...] = 0.0
        return {"kin": (self._x[:na], self._v[:na], self._w[:na]),
                "loads": (self._force[:na], self._torque[:na]),
                "props": (self._radius[:na], self._mass[:na], self._inertia[:na],
                          self._type[:na]),
                "x_ref": self._x_ref[:na], "wall_hist": self._wall_hist[:na],
                "wall_reach": self._wall_reach[:na],
                "fluid": (self._coef[:na], self._fluid_force[:na], self._impulse[:na]),
                "acc": acc, "start": self._start[: na + 1], "partners": self._partners,
                "images": self._images, "hist": self._hist, "slot_of": self._slot_of}
