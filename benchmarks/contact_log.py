"""Every pair contact of a run, with the relative motion before and after it, and the exact
two-body outcome of the same approach (issue 14's cooling-gas error: the collision-averaged
restitution).

A :class:`ContactLog` is called after every step (and, in a multirate coarse step, after
every sub-step: :func:`record_substeps`) on the state the step produced. For every slot of
the half neighbour list it tests whether the pair touches (|x_j - x_i| < R_i + R_j, with the
slot's periodic image). A pair that touches now and did not at the last call opens a contact
with the relative position and velocity of j from i at the last call (free flight: no force
of this contact has acted yet, in every scheme); a pair that touched and does not any more
closes it with the relative position and velocity now (every force of it applied). Inside a
multirate coarse step the pairs with an inactive end are skipped (they cannot touch: the
scheme's own check). A contact is *isolated* when neither particle touched a third one at
any recorded state of the contact (multi-body contacts change the outcome in exact dynamics
too; a contact open at the first scan counts as not isolated). Slots move at list rebuilds
and reorderings: the open contacts are carried by the particles' persistent ids.

:func:`collision_restitutions` turns each isolated contact into the normal restitution the
scheme produced, e' = v_n,out / (-v_n,in), both normal velocities taken where the free-flight
lines before and after the contact cross the contact distance (so the step's phase does not
enter), and the exact e' of the same approach: the two-body problem of the LSD law from the
exact touching point, integrated to separation by RK4 at t_c / 500. For a head-on contact
that is the law's e; an oblique one differs (the normal turns during a soft contact).

Benchmark instrumentation, not part of the package: it costs a pass over the list per call
and forces one step per backend call, so the runs that time a scheme are separate,
uninstrumented runs of the same deterministic trajectory.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from grainflow.backends.cpu.launchers import run_step_size


@njit(cache=True)
def _scan(x, v, x_prev, v_prev, box, radius, start, partners, images, shifts, active,
          use_active, touching, onset, multi, count, events):
    """One call of the log (module docstring): updates ``touching``, ``onset`` (relative
    position [m] and velocity [m/s] of j from i at the last recorded state before the
    contact, minimum image in the periodic ``box`` [m]) and ``multi`` per slot; writes the
    contacts that ended into ``events`` (rows: onset r (3), v (3), first separated state's
    r (3), v (3), isolated 0/1; ``events`` holds at least one row per slot); returns their
    number."""
    n = x.shape[0]
    for i in range(n):
        count[i] = 0
    # per slot: 0 skipped (an inactive end), 1 apart, 2 touching; each particle's contacts
    now = np.zeros(partners.shape[0], dtype=np.int8)
    for i in range(n):
        if use_active and active[i] == 0:
            continue
        for s in range(start[i], start[i + 1]):
            j = partners[s]
            if use_active and active[j] == 0:
                continue
            c = images[s]
            dx = (x[j, 0] - x[i, 0]) + shifts[c, 0]
            dy = (x[j, 1] - x[i, 1]) + shifts[c, 1]
            dz = (x[j, 2] - x[i, 2]) + shifts[c, 2]
            reach = radius[i] + radius[j]
            now[s] = 1
            if dx * dx + dy * dy + dz * dz < reach * reach:
                now[s] = 2
                count[i] += 1
                count[j] += 1
    k = 0
    for i in range(n):
        for s in range(start[i], start[i + 1]):
            if now[s] == 0 or (now[s] == 1 and touching[s] == 0):
                continue
            j = partners[s]
            c = images[s]
            crowded = count[i] > 1 or count[j] > 1
            if now[s] == 2 and touching[s] == 0:
                for a in range(3):
                    d = x_prev[j, a] - x_prev[i, a]
                    onset[s, a] = d - box[a] * np.floor(d / box[a] + 0.5)
                    onset[s, 3 + a] = v_prev[j, a] - v_prev[i, a]
                multi[s] = 1 if crowded else 0
                touching[s] = 1
            elif now[s] == 2:
                if crowded:
                    multi[s] = 1
            else:
                for a in range(6):
                    events[k, a] = onset[s, a]
                events[k, 6] = (x[j, 0] - x[i, 0]) + shifts[c, 0]
                events[k, 7] = (x[j, 1] - x[i, 1]) + shifts[c, 1]
                events[k, 8] = (x[j, 2] - x[i, 2]) + shifts[c, 2]
                for a in range(3):
                    events[k, 9 + a] = v[j, a] - v[i, a]
                events[k, 12] = 0.0 if multi[s] else 1.0
                k += 1
                touching[s] = 0
    return k


class ContactLog:
    """The contacts of one run (module docstring). ``contacts()`` returns an (m, 13) array:
    relative position [m] and velocity [m/s] of j from i at the last state before the
    contact and at the first state after it, isolated (1.0) or not (0.0)."""

    def __init__(self, sim):
        self.sim = sim
        self._partners = None
        self._touching = np.zeros(0, dtype=np.int8)
        self._onset = np.zeros((0, 6))
        self._multi = np.zeros(0, dtype=np.int8)
        self._count = np.zeros(0, dtype=np.int32)
        self._events = np.zeros((0, 13))
        self._v_prev = None
        self._done = []
        self.calls = 0

    def _slot_keys(self, nl, ids):
        owners = np.repeat(np.arange(nl.start.shape[0] - 1), np.diff(nl.start))
        a = ids[owners].astype(np.int64)
        b = ids[nl.partners].astype(np.int64)
        return np.minimum(a, b) * (1 << 31) + np.maximum(a, b)

    def _follow_list(self):
        """Carry the open contacts to a new list (rebuild or reordering) by particle id."""
        nl = self.sim.neighbors
        ids = self.sim.state.id
        self._list_changed = self._partners is not nl.partners
        if not self._list_changed:
            return
        m = nl.partners.shape[0]
        touching = np.zeros(m, dtype=np.int8)
        onset = np.zeros((m, 6))
        multi = np.zeros(m, dtype=np.int8)
        if self._partners is not None and np.any(self._touching):
            open_ = np.flatnonzero(self._touching)
            old_keys = self._old_keys[open_]
            new_keys = self._slot_keys(nl, ids)
            order = np.argsort(new_keys, kind="stable")
            pos = np.searchsorted(new_keys[order], old_keys)
            if np.any(pos >= m) or np.any(new_keys[order][np.minimum(pos, m - 1)] != old_keys):
                raise RuntimeError("contact log: a touching pair is missing from the new list")
            slots = order[pos]
            touching[slots] = 1
            onset[slots] = self._onset[open_]
            multi[slots] = self._multi[open_]
        self._touching, self._onset, self._multi = touching, onset, multi
        self._partners = nl.partners
        self._old_keys = self._slot_keys(nl, ids)
        if self._count.shape[0] != self.sim.state.n:
            self._count = np.zeros(self.sim.state.n, dtype=np.int32)
        if self._events.shape[0] < m:
            self._events = np.zeros((max(m, 1024), 13))

    def __call__(self, active=None) -> bool:
        """Record the current state (``active``: the multirate active mask, or None for
        every particle). Returns False (a ``should_stop`` that never stops)."""
        nl = self.sim.neighbors
        st = self.sim.state
        if not (nl.valid and nl.start.shape[0] == st.n + 1):
            self._v_prev = None          # (before the first step: nothing to scan yet)
            return False
        self._follow_list()
        if self._v_prev is None or self._v_prev.shape != st.v.shape:
            self._x_prev, self._v_prev = st.x.copy(), st.v.copy()
            self._ids_prev = st.id.copy()
        elif self._list_changed and not np.array_equal(self._ids_prev, st.id):
            # a reordering (it comes with a new list): follow the ids
            row_of = np.empty(int(self._ids_prev.max()) + 1, dtype=np.int64)
            row_of[self._ids_prev] = np.arange(self._ids_prev.shape[0])
            self._x_prev = self._x_prev[row_of[st.id]]
            self._v_prev = self._v_prev[row_of[st.id]]
            self._ids_prev = st.id.copy()
        box = self.sim.domain.length
        k = _scan(st.x, st.v, self._x_prev, self._v_prev, box, st.radius, nl.start,
                  nl.partners, nl.images, nl.shifts,
                  active if active is not None else self._touching, active is not None,
                  self._touching, self._onset, self._multi, self._count, self._events)
        self._x_prev[...] = st.x
        self._v_prev[...] = st.v
        if not self.calls:
            # contacts already open at the first scan have no onset: never isolated
            self._multi[self._touching == 1] = 1
        if k:
            self._done.append(self._events[:k].copy())
        self.calls += 1
        return False

    def contacts(self) -> np.ndarray:
        return np.concatenate(self._done) if self._done else np.zeros((0, 13))


def record_substeps(backend, log):
    """Make ``backend.multirate_substeps`` run its sub-steps one call each and call ``log``
    with the active mask after every one (the same sub-steps in the same order: the same
    state, bitwise; the totals combined as the compiled loop combines them)."""
    inner = backend.multirate_substeps

    def substeps(system, terms, dt, n_sub, active, idx):
        total = np.zeros(5)
        for _ in range(int(n_sub)):
            stats, t = inner(system, terms, dt, 1, active, idx)
            total[0] = max(total[0], t[0])
            for k in range(1, 4):
                if t[k] > 0.0:
                    total[k] = 1.0
            total[4] = max(total[4], t[4])
            log(active)
        t[:] = total
        return stats, t

    backend.multirate_substeps = substeps


def _crossing(r, v, reach, forward):
    """Time t [s] at which the free-flight line r + v t crosses |.| = ``reach`` [m]: the
    first crossing after 0 (``forward``, r outside, approaching) or the last one before 0
    (r outside, separating); rows of (m, 3) arrays."""
    a = np.sum(v * v, axis=1)
    b = np.sum(r * v, axis=1)
    c = np.sum(r * r, axis=1) - reach * reach
    disc = np.sqrt(np.maximum(b * b - a * c, 0.0))
    # forward: the smaller root (entering); backward: the larger root (leaving)
    return (-b - disc) / a if forward else (-b + disc) / a


def collision_restitutions(events, reach, k_n, eta_n, m_eff, t_c, substeps=500):
    """(e' of the scheme, exact e') of every isolated contact in ``events`` (the rows of
    :meth:`ContactLog.contacts`), for the LSD law k_n [N/m], eta_n [kg/s] between spheres
    of effective mass m_eff [kg] that touch at distance ``reach`` [m] (module docstring)."""
    ev = events[events[:, 12] > 0.5]
    r0, v0, r2, v2 = ev[:, 0:3], ev[:, 3:6], ev[:, 6:9], ev[:, 9:12]
    t1 = _crossing(r0, v0, reach, True)
    rc = r0 + v0 * t1[:, None]
    v_in = np.sum(v0 * rc, axis=1) / reach
    t2 = _crossing(r2, v2, reach, False)
    v_out = np.sum(v2 * (r2 + v2 * t2[:, None]), axis=1) / reach
    e_scheme = v_out / -v_in

    def accel(r, v):
        dist = np.sqrt(np.sum(r * r, axis=1))
        n = r / dist[:, None]
        vn = np.sum(v * n, axis=1)
        f = k_n * (reach - dist) - eta_n * vn        # on j, along n (tensile allowed)
        return n * (f / m_eff)[:, None]

    def rk4(r, v, h):
        h = h[:, None]
        a1 = accel(r, v)
        a2 = accel(r + 0.5 * h * v, v + 0.5 * h * a1)
        a3 = accel(r + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2)
        a4 = accel(r + h * (v + 0.5 * h * a2), v + h * a3)
        return (r + h * v + h * h / 6.0 * (a1 + a2 + a3),
                v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))

    h = np.full(ev.shape[0], t_c / substeps)
    r, v = rc.copy(), v0.copy()           # the touching point (the force jumps there)
    e_exact = np.full(ev.shape[0], np.nan)
    live = np.arange(ev.shape[0])
    for _ in range(20 * substeps):
        if live.size == 0:
            break
        rn, vn_ = rk4(r[live], v[live], h[live])
        out = np.sqrt(np.sum(rn * rn, axis=1)) >= reach
        if np.any(out):
            k = live[out]
            # the crossing inside the step: |r| linear in time, then one partial step
            d0 = np.sqrt(np.sum(r[k] * r[k], axis=1)) - reach
            d1 = np.sqrt(np.sum(rn[out] * rn[out], axis=1)) - reach
            theta = np.clip(d0 / (d0 - d1), 0.0, 1.0)
            rp, vp = rk4(r[k], v[k], theta * h[k])
            e_exact[k] = (np.sum(vp * rp, axis=1) / np.sqrt(np.sum(rp * rp, axis=1))) / -v_in[k]
        stay = ~out
        r[live[stay]] = rn[stay]
        v[live[stay]] = vn_[stay]
        live = live[stay]
    return e_scheme, e_exact


def record_fixed_runs(backend, log):
    """Make ``backend.euler_steps`` take its run of steps one call each and call ``log``
    after every step: the same steps (the compiled loop's own rule between the calls,
    ``launchers.run_step_size``), so the same state, bitwise, and the same rebuild schedule
    as the uninstrumented run."""
    inner = backend.euler_steps

    def steps(system, terms, dt, k_max, t, t_stop, t_end, eps_end, disp2_limit,
              overlap_limit, land=False):
        taken = 0
        full = dt * (1.0 + 1e-9)
        stats, scan = np.zeros((0, 4)), np.zeros(4)     # (no step yet: not read)
        while taken < k_max:
            s = run_step_size(taken, scan, stats, stats.shape[0], disp2_limit, overlap_limit,
                              t, t_stop, t_end, eps_end, dt, full, land)
            if s == 0.0:
                break
            k, t, stats, scan = inner(system, terms, s, 1, t, t_stop, t_end, eps_end,
                                      disp2_limit, overlap_limit, land)
            taken += k
            log()
        return taken, t, stats, scan

    backend.euler_steps = steps
