"""Multirate (local) time stepping (``scheme = "multirate"``, issue 14): symplectic Euler
sub-steps for the particles in or near a contact, one exact free-flight step for the rest.

Each coarse step of dt_C = ``substeps`` x dt (dt the fixed step t_c / tcoll_ratio):

1. **Active set**: the *core*, every particle that touches something now or can touch a
   listed partner or a plane wall within dt_C in free flight (``backend.mark_active`` with
   no gap; a surface of revolution within reach always marks), then its closure
   (``backend.grow_active``): every listed partner of an active particle that could come
   within the contact distance plus a gap ``(1 + margin) 2 v_max dt_C`` of it within dt_C
   is active too, and so on. Only an active particle can leave its free flight within dt_C
   (it collides), by at most the gap while no speed exceeds v_max (the largest speed now; a
   collision turns a velocity by at most 2 v_max); two inactive particles fly freely,
   exactly, and cannot touch, so no pair is split and no gap is needed between them.
   ``margin`` is the safety factor on the gap. Springs of pairs and walls not touching are
   reset, as any force evaluation would.
2. **Sub-steps** (``backend.multirate_substeps``): ``substeps`` symplectic Euler steps of dt of
   the active particles, forces from the pairs of two active particles, the walls, gravity;
   the inactive particles wait. Where no wall moves the backend runs them in one parallel
   region, each thread stepping its own clusters of the active set (particles joined by
   active pairs exert no force on another cluster during the sub-steps:
   :mod:`grainflow.backends.cpu.cluster_launchers`).
3. **Free flight** of the inactive particles over dt_C, exact under gravity:
   x' = x + v dt_C + g dt_C^2 / 2, v' = v + g dt_C.
4. **Check**: no inactive particle may touch anything at the end, and no particle may have left
   the skin; otherwise the coarse step is undone (state and springs restored) and redone as
   ``substeps`` fixed Euler steps of every particle (``redos`` counts them). The check is
   the pass that starts the next coarse step's active set (step 1): one pass over the list
   per coarse step where the state is not changed between coarse steps.

A pair is always evaluated from both sides or not at all, so its forces are equal and
opposite: momentum is conserved to round-off. With every particle active, the coarse step is
``substeps`` fixed Euler steps (``backend.euler_steps``): bitwise fixed Euler. Before the
coarse step the list is rebuilt when a coarse step could carry a particle out of the skin,
with a skin sized for dt_C (at most ``FREE_SKIN_DIAMETERS`` diameters, as the free-flight
scheme). A coarse step never passes the time a hook must act at or the landing time: where a
full one does not fit before it, a *partial* coarse step of the k whole fine steps that fit
runs instead (k >= ``min_partial``; the rest, less than a fine step, or fewer than
``min_partial`` of them, are fixed steps on the same grid); its active set is the one marked
for a full coarse step where that is at hand (valid for a shorter horizon), and the check at
its end marks for a full one. Where a coarse step of k sub-steps gives way to fixed steps
(every particle active, or a redo), exactly k fixed steps follow before the next coarse step,
however the caller splits them into calls (one step per call or runs of steps): the schedule,
and so the trajectory, does not depend on the wall-time limits that size a call
(``fixed_left``, checkpointed).

With a gas (CFD-DEM, :mod:`grainflow.fluid.coupling`): the fluid force F = C - B v is frozen
over each fluid step (B and C fixed, :mod:`grainflow.forces.fluid`), so the sub-steps see it at
every sub-step's velocity, as fixed Euler does, and the free flight of an inactive particle is
the exact solution of m dv/dt = m g + C - B v over dt_C
(:func:`~grainflow.kernels.update_body.relaxed_flight_update`), its fluid impulse
m (v' - v) - m g dt_C booked exactly. The flight then leaves the gravity parabola the onset
predictions assume by at most |b| dt_C^2 / 2 + |g| k dt_C^3 / 6 (b the fluid's acceleration,
k = B / m: :meth:`MultirateIntegrator.fluid_deviation`); twice the largest such distance widens
both the core's and the closure's gap and the skin's travel. A coarse step never crosses the
end of a fluid step (its landing time). The check and the redo are as without a gas (a redo
restores the impulse field too).

Moving plane walls: their onsets are predicted at their constant velocity (the onset
bodies take the wall's velocity), the sub-steps move their rows by dt with each sub-step (the
sums of fixed Euler's steps), a redo restores the rows, and no coarse step crosses a wall's
motion start (``system.step_horizon`` ends there).

Static mesh walls: a particle joins the core where its gap to a mesh (``backend.mesh_gaps``:
centre distance to the nearest triangle, less its radius) is within its free flight's reach
over dt_C, |v| dt_C + |g| dt_C^2 / 2 (plus the fluid's deviation); the meshes' grids list
every triangle within that reach. The sub-steps then run from Python with the mesh pass of
the active particles between the pair pass and the particle pass
(``backend.multirate_substeps_with_meshes``); the inactive particles' mesh springs are emptied
(they touch no mesh), and an inactive particle touching a mesh at the end is a redo. Not yet
with moving meshes or moving surfaces of revolution (their rim joints are re-marked from
Python every step): :meth:`attach` refuses them with a clear error.

Counters (:meth:`diagnostics`, checkpoint): coarse steps (partial ones among them), fixed
steps, redos, the mean active fraction, force evaluations of the active set, particle
updates.
"""

from __future__ import annotations

import math

import numpy as np

from ..forces.walls import runs_can_move
from .base import StepResult
from .euler import EulerIntegrator
from .free_flight import SKIN_MARGIN, capped_skin, free_flight_allowed

DEFAULT_SUBSTEPS = 50
"""Default sub-steps per coarse step: dt_C = t_c at tcoll_ratio 50. With the closure marking,
50 beat 25 in six of seven measured rows (docs/adaptive.md: the 1e4 frictional gas 3.43x /
4.16x against 2.72x / 3.00x; the cooling gas at N = 1e4, omega_c t_c = 0.005, 3.74x against
3.43x; the quick protocol's cost at epsilon* 2.43x against 1.73x and 1.33x against 1.29x) and
lost 6 % in one (the N = 1e4 cooling gas at omega_c t_c = 0.04: 2.20x against 2.33x); with the
gathered sub-steps (eighteenth session) 50 beat 25 at 0.04 as well, in three runs of three
(3.28-4.33x against 3.15-3.60x)."""
DEFAULT_MARGIN = 0.25
"""Default safety factor on the active set's gap: 1.25 x 2 v_max dt_C."""
PARTIAL_FRACTION = 4
"""A partial coarse step (before a landing time or a hook, where a full one does not fit)
takes at least substeps / PARTIAL_FRACTION sub-steps (and 2); shorter remainders are fixed
steps: a coarse step's own passes (marking, closure, free flight, the copy for a redo) cost
about as much as several fixed steps of every particle (docs/adaptive.md, the profiles)."""


class MultirateIntegrator(EulerIntegrator):
    """Two-level multirate stepping (module docstring). ``dt`` [s]: the fine step (default the
    system's, t_c / tcoll_ratio); ``substeps``: fine steps per coarse step; ``margin`` [-]:
    the safety factor on the active set's gap, (1 + margin) 2 v_max dt_C; ``min_partial``:
    the fewest sub-steps of a partial coarse step (default substeps / PARTIAL_FRACTION, at
    least 2)."""

    name = "multirate"
    runs_move_walls = True        # (its runs of fixed steps and its sub-steps move the rows)

    def __init__(self, dt: float | None = None, substeps: int = DEFAULT_SUBSTEPS,
                 margin: float = DEFAULT_MARGIN, min_partial: int | None = None):
        super().__init__(dt)
        if int(substeps) != substeps or substeps < 2:
            raise ValueError(f"substeps: must be an integer >= 2, got {substeps!r}")
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"margin: must be >= 0, got {margin!r}")
        if min_partial is None:
            min_partial = max(2, int(substeps) // PARTIAL_FRACTION)
        if int(min_partial) != min_partial or not 2 <= min_partial <= substeps:
            raise ValueError(f"min_partial: must be an integer in [2, substeps = {substeps}], "
                             f"got {min_partial!r}")
        self.substeps = int(substeps)
        self.margin = float(margin)
        self.min_partial = int(min_partial)
        self.coarse_steps = 0
        self.partial_steps = 0
        self.fine_steps = 0
        self.redos = 0
        self.active_sum = 0.0
        self.force_evaluations = 0
        self.particle_updates = 0
        self.last_active_fraction = math.nan
        self._base_skin = None
        self._next = (np.zeros(0, dtype=np.int8),)
        self._next_key = None         # system version at which _next (flags, idx, rest) holds
        # (None in _next: that state was marked, its motion is current, a rebuild is due)
        self._next_list = None        # and the list it was marked on
        self._next_horizon = 0.0      # and the horizon it was marked for [s]
        self._fixed_left = 0          # fixed steps owed before the next coarse step
        self._deviation = 0.0         # the fluid's deviation over dt_C at the last marking [m]

    def attach(self, system) -> None:
        if any(any(m.velocity) for m in system.meshes):
            raise ValueError("scheme 'multirate' does not support moving triangle-mesh walls "
                             "yet; use 'euler' or a static mesh")
        if not runs_can_move(system.walls):
            raise ValueError("scheme 'multirate' does not support moving surfaces of "
                             "revolution yet (their rim joints are re-marked every step); "
                             "use 'euler' or 'adaptive', or a moving plane wall")

    # -- one coarse step ----------------------------------------------------------------------
    def _coarse_ready(self, system, terms, step: float, remaining: float) -> int:
        """Sub-steps [-] of the coarse step that may start now (0: none, fixed steps): the
        full ``substeps`` where they fit before the step horizon (the next hook, a wall's
        motion start) and ``remaining`` [s] (the landing time), else a partial coarse step
        of as many whole fine steps as fit, if that is at least :attr:`min_partial`."""
        if not free_flight_allowed(system, terms, fluid=True, moving_planes=True,
                                   static_meshes=True):
            return 0
        nl = system.neighbors
        if system.state.n == 0 or not (nl.valid and nl.x_ref.shape[0] == system.state.n):
            return 0
        room = min(system.step_horizon, remaining)
        if room >= self.substeps * step * (1.0 + 1e-9):
            return self.substeps
        k = int(room / (step * (1.0 + 1e-9)))
        return k if k >= self.min_partial else 0

    def _gap(self, vmax: float, coarse: float) -> float:
        """The active set's distance margin [m]: (1 + margin) 2 v_max dt_C, the most a
        particle's path can leave its free flight in a coarse step if no speed exceeds
        v_max (a collision turns a velocity by at most 2 v_max), plus twice the fluid's
        deviation (:meth:`fluid_deviation`) where a gas acts."""
        return (1.0 + self.margin) * 2.0 * vmax * coarse + 2.0 * self._deviation

    @staticmethod
    def fluid_deviation(system, terms, horizon: float) -> float:
        """The largest distance [m] by which a particle's free flight under the frozen fluid
        force (F = C - B v; :mod:`grainflow.forces.fluid`) can leave its flight under
        gravity alone within ``horizon`` [s] (0 without a fluid): with b = (C - B v) / m the
        fluid's acceleration now and k = B / m, the flight is x + v t + (g + b) phi2(t)
        with t^2 / 2 - k t^3 / 6 <= phi2 <= t^2 / 2 (:func:`~grainflow.kernels.
        update_body.relaxation_weights`), so it is within
        |b| t^2 / 2 + |g| k t^3 / 6 of x + v t + g t^2 / 2. A pair's separation leaves
        its free-flight line by at most twice the largest such distance; the onset
        predictions (``mark_active``, ``grow_active``) take it as a gap."""
        if not any(getattr(t, "name", "") == "fluid" for t in terms):
            return 0.0
        st = system.state
        n = st.n
        if n == 0:
            return 0.0
        m = st.mass[:n]
        k = st.fluid_coefficient[:n] / m
        b = np.linalg.norm(st.fluid_force[:n] - st.fluid_coefficient[:n, None] * st.v[:n],
                           axis=1) / m
        g = float(np.linalg.norm(system.gravity))
        h = float(horizon)
        return float(np.max(0.5 * h * h * b + g * h * h * h / 6.0 * k))

    def _travel(self, system, backend, coarse: float) -> float:
        """After :meth:`mark_active`: the farthest a particle can travel in a coarse step
        [m]: twice the largest speed now (speeds may grow in contacts), gravity's fall and
        the fluid's deviation."""
        vmax, _ = backend.last_mark_motion()
        gmag = float(np.linalg.norm(system.gravity))
        return 2.0 * vmax * coarse + 0.5 * gmag * coarse * coarse + self._deviation

    def _rebuild_due(self, system, backend, coarse: float) -> bool:
        """After :meth:`mark_active`: whether a coarse step could carry a particle out of the
        list's skin (the list must be rebuilt before it)."""
        _, disp = backend.last_mark_motion()
        travel = self._travel(system, backend, coarse)
        return not travel <= SKIN_MARGIN * (0.5 * system.neighbors.skin - disp)

    def _skin_for(self, system, backend, coarse: float) -> bool:
        """After :meth:`mark_active`: rebuild the list if a coarse step could carry a
        particle out of the skin (:meth:`_rebuild_due`), with a skin wide enough for two
        coarse steps (at most FREE_SKIN_DIAMETERS diameters). Returns whether it rebuilt."""
        nl = system.neighbors
        if not self._rebuild_due(system, backend, coarse):
            return False
        travel = self._travel(system, backend, coarse)
        if self._base_skin is None:
            self._base_skin = nl.skin
        backend.rebuild(system, skin=max(self._base_skin,
                                         capped_skin(system, 4.0 * travel / SKIN_MARGIN)))
        return True

    def _save(self, system):
        """What a redo needs: the kinematics and the springs (the loads are outputs of the
        steps that redo it)."""
        st = system.state
        a = st.arrays
        keys = (("x", "v", "omega") + (("wall_history",) if len(system.walls) else ())
                + (("fluid_impulse",) if "fluid_impulse" in a else ())
                + (("mesh_history",) if system.meshes else ()))
        rows = system.wall_rows.copy() if system.walls_moving else None
        return ({k: a[k][: st.n].copy() for k in keys}, system.neighbors.history.copy(), rows)

    @staticmethod
    def _restore(system, saved) -> None:
        arrays, hist, rows = saved
        st = system.state
        for k, val in arrays.items():
            st.arrays[k][: st.n] = val
        system.neighbors.history[...] = hist
        if rows is not None:                # the sub-steps moved the walls' rows
            system.wall_rows[...] = rows

    def _active_set(self, system, backend, terms, coarse: float):
        """(flags, sorted active indices, the others) at the committed state (copies): the
        particles that touch something or can touch it within dt_C in free flight
        (``backend.mark_active`` with no gap), closed over the list with the gap
        (``backend.grow_active``) sized from the largest speed now, which the same pass
        measures."""
        core, _ = self._core(system, backend, terms, coarse)
        vmax, _ = backend.last_mark_motion()
        flags, idx, rest = backend.grow_active(system, core, coarse, self._gap(vmax, coarse))
        return flags.copy(), idx.copy(), rest.copy()

    def _core(self, system, backend, terms, coarse: float):
        """The core of the active set (``backend.mark_active``: pairs and analytic walls),
        with mesh walls the particles whose gap to a mesh (``backend.mesh_gaps``) their free
        flight can close within dt_C, |v| dt_C + |g| dt_C^2 / 2 plus the fluid's deviation;
        returns (core flags, the mesh gaps [m] or None without meshes)."""
        self._deviation = self.fluid_deviation(system, terms, coarse)
        core = backend.mark_active(system, terms, coarse, 2.0 * self._deviation)
        if not system.meshes:
            return core, None
        st = system.state
        vmax, _ = backend.last_mark_motion()
        gmag = float(np.linalg.norm(system.gravity))
        fall = 0.5 * gmag * coarse * coarse + self._deviation
        reach = vmax * coarse + fall
        # the meshes' grids list every triangle within r_max + reach; reach is rounded up to
        # a power of two of r_max / 4 so the grids are rebuilt only as it grows
        r_max = float(st.radius[: st.n].max())
        quantum = 0.25 * r_max * 2.0 ** max(0, math.ceil(math.log2(max(reach, 1e-300)
                                                                   / (0.25 * r_max))))
        gaps = backend.mesh_gaps(system, quantum)
        speed = np.sqrt(np.einsum("ij,ij->i", st.v[: st.n], st.v[: st.n]))
        core[gaps <= speed * coarse + fall] = 1
        return core, gaps

    @staticmethod
    def _empty_mesh_slots(system, backend, rest) -> None:
        """Empty the mesh springs of the inactive particles ``rest`` (they touch no mesh, so
        any evaluation would), in both buffers: the sub-steps' mesh pass writes only the
        active particles' rows."""
        if not system.meshes or rest.size == 0:
            return
        for h in (system.state.arrays["mesh_history"], backend.mesh_history_next):
            rows = rest[h[rest, :, 0].max(axis=1) >= 0.0]
            if rows.size:
                h[rows, :, 0] = -1.0
                h[rows, :, 1:] = 0.0

    def _coarse_step(self, system, backend, terms, step: float, fixed,
                     k: int | None = None) -> StepResult:
        """One coarse step of ``k`` sub-steps (default ``substeps``; fewer for a partial coarse
        step before a landing or a hook); ``fixed()`` gives the fixed Euler step(s) of every
        particle that replace it where every particle is active or the check fails."""
        k = self.substeps if k is None else int(k)
        coarse = k * step
        full = self.substeps * step
        n = system.state.n
        marked_here = (self._next_key == system.version
                       and self._next_list is system.neighbors.partners)
        if (marked_here and self._next is not None and self._next[0].shape[0] == n
                and coarse <= self._next_horizon):
            # the check of the last coarse step marked this state already, for a horizon at
            # least this step's (an active set for a longer horizon holds for a shorter one)
            flags, idx, rest = self._next
            if self._skin_for(system, backend, coarse):
                flags, idx, rest = self._active_set(system, backend, terms, coarse)
        elif marked_here and self._next is None:
            # the check marked this state and found a rebuild due (its motion is current):
            # rebuild first, then mark once
            self._skin_for(system, backend, coarse)
            flags, idx, rest = self._active_set(system, backend, terms, coarse)
        else:
            flags, idx, rest = self._active_set(system, backend, terms, coarse)
            if self._skin_for(system, backend, coarse):
                flags, idx, rest = self._active_set(system, backend, terms, coarse)
        self._next_key = None
        self.last_active_fraction = idx.size / n
        if idx.size == n:
            self._fixed_left = k
            return fixed()
        saved = self._save(system)
        if system.meshes:
            self._empty_mesh_slots(system, backend, rest)
            stats, totals = backend.multirate_substeps_with_meshes(system, terms, step, k,
                                                                   flags, idx)
        else:
            stats, totals = backend.multirate_substeps(system, terms, step, k, flags, idx)
        stats = stats.copy()
        kin, loads = backend.kinematics(system), backend.loads(system)
        scan = backend.ballistic_step(system, terms, coarse, kin, loads, idx=rest)
        disp2 = max(float(totals[0]), float(scan[0]))
        bad = bool(totals[1] > 0 or scan[1] > 0)
        outside = bool(totals[2] > 0 or scan[2] > 0)
        # the check (nothing inactive touches, nothing left the skin), in the pass that
        # starts the next coarse step's active set (marked for a full coarse step)
        core, gaps = self._core(system, backend, terms, full)
        split = bool(np.any(backend.last_touching()[rest])) if rest.size else False
        if gaps is not None and rest.size:
            split = split or bool(np.any(gaps[rest] <= 0.0))
        if (split or not disp2 <= (0.5 * system.neighbors.skin) ** 2) and not bad:
            self._restore(system, saved)
            self.redos += 1
            self._fixed_left = k
            return fixed()
        vmax, _ = backend.last_mark_motion()
        if self._rebuild_due(system, backend, full):
            # the next coarse step rebuilds the list first and marks after it: no closure now
            self._next = None
        else:
            nxt = backend.grow_active(system, core, full, self._gap(vmax, full))
            self._next = tuple(a.copy() for a in nxt)
        self._next_key = system.version + 1        # the version the commit will give
        self._next_list = system.neighbors.partners
        self._next_horizon = full
        self.coarse_steps += 1
        if k < self.substeps:
            self.partial_steps += 1
        self.active_sum += idx.size / n
        self.force_evaluations += k
        self.particle_updates += k * idx.size + rest.size
        return StepResult(coarse, kin, loads, stats, disp2, bad, outside,
                          force_evaluations=k,
                          extra={"active_fraction": idx.size / n}, in_place=True,
                          walls_moved=True)

    def _fixed_steps(self, system, backend, terms, step, k_max, t, t_stop, t_end, eps_end,
                     disp2_limit, overlap_limit) -> StepResult:
        """Up to ``k_max`` fixed Euler steps of every particle in one backend call (the
        list's own skin back first, and the run's displacement limit with it, as a single
        step's list check would see it)."""
        self._unwiden(system)
        disp2_limit = min(disp2_limit, (0.5 * system.neighbors.skin) ** 2)
        k, t_new, stats, scan = backend.euler_steps(
            system, terms, step, k_max, t, t_stop, t_end, eps_end, disp2_limit,
            overlap_limit)
        self.fine_steps += k
        self.force_evaluations += k
        self.particle_updates += k * system.state.n
        self._fixed_left = max(0, self._fixed_left - k)
        return StepResult(step, backend.kinematics(system), backend.loads(system), stats,
                          float(scan[0]), bool(scan[1] > 0), bool(scan[2] > 0),
                          force_evaluations=k, steps=k, end_time=t_new, in_place=True,
                          walls_moved=True)

    # -- protocol --------------------------------------------------------------------------------
    def advance(self, system, backend, terms, dt_limit: float | None = None,
                dt: float | None = None) -> StepResult:
        step = float(dt) if dt is not None else self.next_dt(system)
        def fixed():
            self._unwiden(system)
            result = super(MultirateIntegrator, self).advance(system, backend, terms,
                                                              dt_limit=dt_limit, dt=dt)
            self.fine_steps += 1
            self.force_evaluations += 1
            self.particle_updates += system.state.n
            self._fixed_left = max(0, self._fixed_left - 1)
            return result

        k = (self._coarse_ready(system, terms, step, math.inf)
             if dt_limit is None and dt is None and not self._fixed_left else 0)
        if k:
            return self._coarse_step(system, backend, terms, step, fixed, k)
        return fixed()

    def _unwiden(self, system) -> None:
        """Back to the list's own skin for fixed steps (the next rebuild uses it)."""
        if self._base_skin is not None:
            system.neighbors.skin = self._base_skin
            self._base_skin = None

    def advance_steps(self, system, backend, terms, k_max: int, t: float, t_stop: float,
                      t_end: float, eps_end: float, disp2_limit: float, overlap_limit: float,
                      dt: float | None = None) -> StepResult:
        """One coarse step where one fits before the next hook and the landing time, else
        fixed Euler steps of every particle in one backend call."""
        step = float(dt) if dt is not None else self.next_dt(system)

        def fixed():
            # after a coarse step's fallback, its fixed steps; at most what the caller allows
            k = min(k_max, self._fixed_left) if self._fixed_left else k_max
            return self._fixed_steps(system, backend, terms, step, k, t, t_stop, t_end,
                                     eps_end, disp2_limit, overlap_limit)

        k = (self._coarse_ready(system, terms, step, t_end - t - eps_end)
             if dt is None and not self._fixed_left else 0)
        if k:
            return self._coarse_step(system, backend, terms, step, fixed, k)
        return fixed()

    def invalidate(self) -> None:
        """Forget the active set marked at the end of the last coarse step."""
        self._next_key = None

    def reset(self) -> None:
        """Nothing to forget."""

    COUNTERS = ("coarse_steps", "fine_steps", "redos", "force_evaluations",
                "particle_updates")
    OPTIONAL_COUNTERS = ("partial_steps",)
    """Counters a checkpoint written before them lacks (read as 0)."""

    def state_dict(self, system=None) -> dict:
        d = {"scheme": self.name, "substeps": self.substeps, "margin": self.margin,
             "active_sum": self.active_sum,
             "base_skin": math.nan if self._base_skin is None else self._base_skin,
             "fixed_left": self._fixed_left}
        d.update({k: getattr(self, k) for k in self.COUNTERS + self.OPTIONAL_COUNTERS})
        return d

    def check_state_dict(self, d: dict, system) -> str | None:
        if d.get("scheme") != self.name:
            return f"integrator state of scheme {d.get('scheme')!r}, expected {self.name!r}"
        missing = [k for k in self.COUNTERS + ("active_sum", "base_skin") if k not in d]
        return f"integrator values {missing} missing" if missing else None

    def load_state_dict(self, d: dict, system, backend=None) -> None:
        why = self.check_state_dict(d, system)
        if why is not None:
            raise ValueError(why)
        for k in self.COUNTERS:
            setattr(self, k, int(d[k]))
        for k in self.OPTIONAL_COUNTERS:
            setattr(self, k, int(d.get(k, 0)))
        self.active_sum = float(d["active_sum"])
        base = float(d["base_skin"])
        self._base_skin = base if math.isfinite(base) else None
        # (checkpoints written before fixed_left existed owe no fixed steps)
        self._fixed_left = int(d.get("fixed_left", 0))

    def diagnostics(self) -> dict:
        """Monitor columns: coarse steps, fixed steps, redos, the mean and last active
        fraction, force evaluations (of the active set, per sub-step) and particle updates."""
        return {"coarse_steps": self.coarse_steps, "partial_steps": self.partial_steps,
                "fine_steps": self.fine_steps,
                "redos": self.redos,
                "active_fraction": (self.active_sum / self.coarse_steps
                                    if self.coarse_steps else math.nan),
                "last_active_fraction": self.last_active_fraction,
                "multirate_force_evaluations": self.force_evaluations,
                "particle_updates": self.particle_updates}
