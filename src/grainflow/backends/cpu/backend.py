"""The CPU backend: the only code that launches CPU kernels or allocates their scratch.

It owns the per-thread pair buffers, the spring scratch (the springs a force evaluation writes
before a step is accepted), the statistics layout and the neighbour-list layout (a half list:
each pair once, owner = lower index at build). Integrators call its methods with the
:class:`~grainflow.system.System`, the force terms and records of trial state
(:mod:`grainflow.backends.records`); the methods launch the fused kernels of
:mod:`grainflow.backends.cpu.launchers`.
"""

from __future__ import annotations

import numba
import numpy as np

from ... import runtime
from ...forces.registry import particle_record
from ...forces.walls import walls_within_reach
from ...geometry.walls import COL_POINT, COL_VELOCITY
from ...kernels.mesh_body import MESH_SLOTS
from ...neighbors.verlet import NeighborList, balanced_bounds
from ...kernels.records import (ANY_LAW, EVERY_OWNER, EVERY_PARTICLE, LINEAR_SLIDING,
                                LIST_GEOMETRY, POS, SPIN, VEL, block_shift)
from ...physics.pair_parameters import MODEL_LSD, P_MU_ROLL
from . import cluster_launchers as C
from . import launchers as L
from .cluster_scratch import ClusterScratch
from .workers import WorkerChooser
from .mesh_launchers import (MESH_N_STATS, MESH_STAT_CONTACTS, MESH_STAT_ENERGY,
                             MESH_STAT_MAX_OVERLAP, MESH_STAT_OVERFLOW, mesh_forces, mesh_gaps)


class MeshSlotOverflow(RuntimeError):
    """More simultaneous mesh contacts at one particle than it has slots (count in args[0])."""


SUBSTEP_PATHS = ("auto", "clusters", "regions")
"""The values of :attr:`CpuBackend.substeps_path`."""


class CpuBackend:
    """Numba CPU backend with ``threads`` chunks of work (default: one per core), run by as
    many worker threads as :class:`~grainflow.backends.cpu.workers.WorkerChooser` finds
    fastest (``adapt_workers=True``, the default) or by ``threads`` workers. Results do not
    depend on the worker count, only on ``threads``.

    Scratch: the pair-load accumulator ``accumulator`` (``pair_buffer`` (threads, n, 6), its
    per-chunk block masks ``buffer_blocks`` (threads,) and block shift; zero between force
    evaluations: the particle passes clear what they read), ``wall_history_next`` (n, n_walls, 3),
    ``mesh_history_next`` (n, slots, 4), ``stats`` (threads, N_STATS), and the per-chunk and
    reduced scans of the fused passes (the per-step launchers allocate nothing:
    :func:`grainflow.jit.cpu_step_launcher`). Resized by :meth:`resize` when the particle
    count changes. A returned scan array is this scratch: read it before the next launch.
    """

    name = "cpu"
    N_STATS = L.N_STATS
    substeps_path = "auto"
    """Which sub-steps :meth:`multirate_substeps` runs (one of :data:`SUBSTEP_PATHS`; set on
    an instance, or on the class for every backend made after): "auto" (the one-region
    cluster sub-steps unless a wall moves or the clusters cannot be dealt evenly),
    "clusters" (those wherever no wall moves) or "regions" (two parallel regions per
    sub-step)."""

    def __init__(self, threads: int | None = None, adapt_workers: bool = True):
        runtime.configure()
        cores = numba.config.NUMBA_NUM_THREADS
        if threads is not None and not 1 <= int(threads) <= cores:
            raise ValueError(f"threads: expected 1 .. {cores} (the cores Numba may use), got "
                             f"{threads}")
        self.threads = int(threads) if threads is not None else cores
        self.chooser = WorkerChooser(self.threads) if adapt_workers else None
        self.workers = self.chooser.current if self.chooser else self.threads
        numba.set_num_threads(self.workers)
        self.stats = np.zeros((self.threads, L.N_STATS))
        self._set_pair_buffer(0)
        self.wall_history_next = np.zeros((0, 0, 3))
        self.mesh_history_next = np.zeros((0, 0, 4))
        self._terms_key = None
        self._law_key = None
        self._law = None
        self._variant = ANY_LAW
        self._free_scan = np.zeros(4)
        self._free_res = np.zeros((0, 4))
        self._empty_stats = np.zeros((0, 0))
        self._all_index = np.zeros(0, dtype=np.int64)
        self._gaps = np.zeros(0)
        self._active = np.zeros(0, dtype=np.int8)
        self._touching = np.zeros(0, dtype=np.int8)
        self._queue = np.zeros(0, dtype=np.int64)
        self._multirate_totals = np.zeros(5)
        self._cluster_tally = np.zeros((self.threads, 5))
        self._cluster_scratch = ClusterScratch(self.threads)
        self.last_substeps_path = None
        """Which sub-steps the last :meth:`multirate_substeps` ran: "clusters" or
        "regions"."""
        self._mark_red = np.zeros(2)
        self._flight_counts = np.zeros(5, dtype=np.int64)
        self._flight = np.zeros(8)
        self._terms_record = None
        self._reach_key = None
        self._mesh_stats = np.zeros((self.threads, MESH_N_STATS))
        self._mesh_part = np.zeros((self.threads, MESH_N_STATS))
        self._chunk_scan = np.zeros((self.threads, 6))
        self._euler_scan = np.zeros(4)
        self._heun_scan = np.zeros(7)
        self._chunk_disp = np.zeros(self.threads)
        self._state_scan = np.zeros((self.threads, 2), dtype=np.int64)

    # -- workers -----------------------------------------------------------------------------
    def begin_step(self) -> None:
        """Make this backend's worker count current (several simulations may share a
        process)."""
        if numba.get_num_threads() != self.workers:
            numba.set_num_threads(self.workers)

    def record_steps(self, seconds: float, steps: int = 1) -> None:
        """Report ``steps`` steps of ``seconds`` [s] each (one call's mean) to the worker
        chooser."""
        if self.chooser is not None:
            change = self.chooser.record(seconds, steps)
            if change is not None:
                self.workers = change
                numba.set_num_threads(change)

    def steps_to_decision(self) -> int:
        """Steps until the worker chooser decides again (a run of steps in one call ends
        there, so that it keeps measuring each setting on its own steps)."""
        return self.chooser.steps_to_decision() if self.chooser is not None else 1 << 30

    # -- layout ------------------------------------------------------------------------------
    def neighbor_list(self, skin: float) -> NeighborList:
        """A neighbour list in this backend's layout (half list packed by owner, one spring
        per pair slot)."""
        return NeighborList(skin)

    def resize(self, system) -> None:
        """Size the scratch for the system's particle count."""
        st = system.state
        n = st.n
        nw = len(system.walls)
        self._set_pair_buffer(n)
        self.wall_history_next = np.zeros((n, nw, 3))
        system.wall_reach = np.full(n, -1, dtype=np.int64)
        self._reach_key = None
        self.mesh_history_next = np.full((n, MESH_SLOTS * len(system.meshes), 4), -1.0)

    def _set_pair_buffer(self, n: int) -> None:
        self.pair_buffer = np.zeros((self.threads, n, 6))
        self.buffer_blocks = np.zeros(self.threads, dtype=np.int64)
        self.accumulator = (self.pair_buffer, self.buffer_blocks,
                            np.array([block_shift(n)], dtype=np.int64))
        self._pending_loads = None

    def _mark_pending(self, accumulator: str = "pairs") -> None:
        """A pass that adds into ``accumulator`` starts ("pairs": the pair buffers;
        "clusters": the gathered sub-steps' own); :meth:`_particle_stage_done` declares its
        loads consumed."""
        self._clear_pending_loads()
        self._pending_loads = accumulator

    def _clear_pending_loads(self) -> None:
        """Zero the accumulator whose loads were never consumed (an evaluation interrupted
        between its pair pass and its particle pass, e.g. by Ctrl-C or a mesh overflow): the
        next pair pass adds into zeros, as it requires."""
        if self._pending_loads == "pairs":
            self.pair_buffer[...] = 0.0
            self.buffer_blocks[...] = 0
        elif self._pending_loads == "clusters":
            self._cluster_scratch.clear()
        self._pending_loads = None

    def new_kinematics(self, n: int) -> tuple:
        """Uninitialised trial-state arrays for n particles: a kinematics record (x [m],
        v [m/s], omega [rad/s]; :mod:`grainflow.kernels.records`)."""
        return (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)))

    def new_loads(self, n: int) -> tuple:
        """A loads record (force [N], torque [N m]) for n particles, zeroed."""
        return (np.zeros((n, 3)), np.zeros((n, 3)))

    # (tuples in the layouts of :mod:`grainflow.kernels.records`)
    @staticmethod
    def kinematics(system) -> tuple:
        a = system.state.arrays
        return (a["x"], a["v"], a["omega"])

    @staticmethod
    def loads(system) -> tuple:
        a = system.state.arrays
        return (a["force"], a["torque"])

    @staticmethod
    def properties(system) -> tuple:
        a = system.state.arrays
        return (a["radius"], a["mass"], a["inertia"], a["type"])

    def law(self, system) -> tuple:
        """(model, pp table, pw table): the contact law's record."""
        self._pair_variant(system)
        return self._law

    def _pair_variant(self, system) -> np.ndarray:
        """The pair body's compile-time variant: :data:`~grainflow.kernels.records.
        LINEAR_SLIDING` when every pp row is the linear law without rolling resistance, else
        :data:`~grainflow.kernels.records.ANY_LAW`. Cached on the tables' identity: the
        System builds its tables once and replaces, never edits, them."""
        key = (system.contacts.model, id(system.pp_table), id(system.pw_table))
        if key != self._law_key:
            linear = (system.contacts.model == MODEL_LSD
                      and not np.any(system.pp_table[..., P_MU_ROLL] > 0.0))
            self._law = (system.contacts.model, system.pp_table, system.pw_table)
            self._variant = LINEAR_SLIDING if linear else ANY_LAW
            self._law_key = key
        return self._variant

    def pairs(self, system, active=EVERY_PARTICLE, owners=None) -> tuple:
        """The pair-list record; ``active``: every particle, or an int8 mask (n,) of the
        particles whose pairs a multirate sub-step evaluates, with ``owners`` their sorted
        int64 indices (the pair pass then visits only those owners, chunk by chunk as the
        list's chunks cut them: :data:`~grainflow.kernels.records.EVERY_OWNER`); then the
        pair body's variant (:meth:`_pair_variant`: in this record, which only the pair
        passes take, so the particle passes compile once whatever the law)."""
        nl = system.neighbors
        if owners is None:
            return (nl.chunk_bounds, nl.partners, nl.images, nl.start, nl.shifts, active,
                    self._pair_variant(system), EVERY_OWNER)
        chunks = np.searchsorted(owners, nl.chunk_bounds).astype(np.int64)
        return (chunks, nl.partners, nl.images, nl.start, nl.shifts, active,
                self._pair_variant(system), owners)

    @staticmethod
    def bounds(system) -> tuple:
        d = system.domain
        return (d.lo_array, d.hi_array, d.periodic_array, system.neighbors.x_ref,
                system.watch_planes)

    def terms_record(self, system, terms) -> tuple:
        """The particle-stage terms' record (cached: its arrays are updated in place), with
        the walls' reach masks brought up to date (:meth:`update_wall_reach`)."""
        self.update_wall_reach(system)
        key = (id(terms), len(terms), id(system.wall_rows), id(system.gravity),
               id(system.wall_reach),
               tuple(t.record_key(system) for t in terms if hasattr(t, "record_key")))
        if key != self._terms_key:
            self._terms_record = particle_record(terms, system)
            self._terms_key = key
        return self._terms_record

    def update_wall_reach(self, system) -> None:
        """Recompute ``system.wall_reach`` (:func:`~grainflow.forces.walls.walls_within_reach`)
        when the neighbour list's layout, the particle count, the walls' rows or their motion
        changed since it was computed: from the positions at the build, the skin and both
        wall-spring buffers (every wall while a wall moves or the list is invalid)."""
        st = system.state
        nl = system.neighbors
        rows = system.wall_rows
        if rows.shape[0] == 0:
            return
        key = (nl.layout_version, st.n, bool(system.walls_moving), rows.tobytes())
        if key == self._reach_key and system.wall_reach.shape[0] == st.n:
            return
        if system.wall_reach.shape[0] != st.n:
            system.wall_reach = np.full(st.n, -1, dtype=np.int64)
        exact = nl.valid and nl.x_ref.shape[0] == st.n
        walls_within_reach(st.n, nl.x_ref if exact else st.x, st.radius, rows, 0.5 * nl.skin,
                           st.arrays["wall_history"], self.wall_history_next,
                           bool(system.walls_moving) or not exact, system.wall_reach)
        self._reach_key = key

    # -- neighbour list ------------------------------------------------------------------------
    def needs_rebuild(self, system) -> bool:
        return system.neighbors.needs_rebuild(system.state.x, self.threads)

    def rebuild(self, system, skin: float | None = None) -> None:
        """Wrap periodic positions and rebuild the list (springs carried by persistent id);
        ``skin`` [m] replaces the list's skin (None: keep it)."""
        st = system.state
        d = system.domain
        d.wrap(st.x)
        system.neighbors.build(st.x, st.radius, st.id, d.lo_array, d.length, d.periodic_array,
                               self.threads, skin=skin)

    def rechunk(self, system) -> None:
        """Cut the list into one chunk per thread of this backend (after a restore)."""
        nl = system.neighbors
        nl.chunk_bounds = balanced_bounds(nl.count, self.threads)

    def permute(self, system, perm: np.ndarray) -> None:
        system.state.permute(perm)
        system.neighbors.permute(perm, self.threads)

    def remove(self, system, keep: np.ndarray) -> None:
        system.state.keep(keep)
        system.neighbors.remove(keep, self.threads)

    # -- force evaluations ---------------------------------------------------------------------
    def _pair_stage(self, system, terms_list, dt, kin, pair_in, pair_out) -> np.ndarray:
        """The pair pass (and the mesh pass) into the accumulator; the particle pass that
        follows consumes it (:meth:`_particle_stage_done`)."""
        self._mark_pending()
        L.pair_forces(self.pairs(system), kin, self.properties(system), self.law(system),
                      pair_in, pair_out, dt, self.accumulator, self.stats)
        if system.meshes:
            self._mesh_pass(system, dt, kin)
        return self.stats

    def euler_scan_scratch(self) -> tuple:
        """The (per-chunk, reduced) scan arrays the Euler particle pass writes, for code that
        launches it directly (benchmarks/step_profile.py, ab_compare.py)."""
        return self._chunk_scan, self._euler_scan

    def discard_pending_loads(self) -> None:
        """Declare the accumulator's contents stale (pair passes launched directly, whose
        loads no particle pass consumed): the next evaluation clears it first."""
        self._pending_loads = "pairs"

    def _particle_stage_done(self) -> None:
        self._pending_loads = None

    def forces(self, system, terms, dt, kin=None, loads=None, pair_in=None, pair_out=None,
               wall_in=None, wall_out=None) -> np.ndarray:
        """Every force term at ``kin`` (default: the committed state) into ``loads`` (default
        the state's force/torque), springs read from ``*_in`` (default: committed) and,
        advanced by v_t dt, written to ``*_out`` (default: the scratch that
        :meth:`commit_springs` makes current). Nothing committed is modified unless passed
        as an output. Returns the per-chunk statistics."""
        st = system.state
        nl = system.neighbors
        kin = self.kinematics(system) if kin is None else kin
        loads = self.loads(system) if loads is None else loads
        pair_in = nl.history if pair_in is None else pair_in
        pair_out = nl.history_next if pair_out is None else pair_out
        wall_in = st.arrays["wall_history"] if wall_in is None else wall_in
        wall_out = self.wall_history_next if wall_out is None else wall_out
        stats = self._pair_stage(system, terms, dt, kin, pair_in, pair_out)
        L.particle_forces(st.n, self.threads, kin, self.properties(system), self.law(system),
                          self.terms_record(system, terms), wall_in, wall_out, dt,
                          self.accumulator, loads, stats)
        self._particle_stage_done()
        self._merge_mesh_stats(system, stats)
        return stats

    def euler_step(self, system, terms, dt, out: tuple, loads: tuple):
        """Forces at the committed state fused with a symplectic Euler step of dt [s] into
        ``out`` (loads into ``loads``), springs into the scratch. Returns (stats, scan)."""
        st = system.state
        nl = system.neighbors
        kin = self.kinematics(system)
        stats = self._pair_stage(system, terms, dt, kin, nl.history, nl.history_next)
        scan = self._euler_scan
        L.euler_pass(st.n, self.threads, kin, self.properties(system), self.law(system),
                     self.terms_record(system, terms), st.arrays["wall_history"],
                     self.wall_history_next, dt, self.accumulator, loads, stats,
                     self.bounds(system), out, self._chunk_scan, scan)
        self._particle_stage_done()
        self._merge_mesh_stats(system, stats)
        return stats, scan

    def euler_steps(self, system, terms, dt, k_max, t, t_stop, t_end, eps_end, disp2_limit,
                    overlap_limit, land=False):
        """Up to ``k_max`` :meth:`euler_step` s and commits in one call
        (:func:`~grainflow.backends.cpu.launchers.euler_steps`: it stops where the caller must
        act; with ``land``, its last step may be the landing step on ``t_end`` [s], as a
        fixed-step scheme's ``landing_limit`` gives it). Not for systems with meshes (their
        pass runs from Python). Returns (steps, new time [s]: exactly ``t_end`` after a
        landing, last step's stats, last step's scan).

        In place: the new state, loads and springs are written over the committed ones (the
        compiled loop takes one array set), which is exact because a particle's update reads
        only its own old values and a spring slot only its own old spring, after the pair pass
        has read every position; one set instead of two measured 1.00-1.18x
        (docs/benchmarks.md). The scratch copies (``history_next``, ``wall_history_next``)
        are left as they were: the next single step overwrites every slot it reads."""
        if system.meshes:
            raise ValueError("euler_steps: mesh walls need their pass from Python each step")
        st = system.state
        nl = system.neighbors
        scan = self._euler_scan
        kin = self.kinematics(system)
        loads = self.loads(system)
        self._clear_pending_loads()
        k, t_new = L.euler_steps(
            k_max, t, dt, t_stop, t_end, eps_end, disp2_limit, overlap_limit, bool(land), st.n,
            self.threads, self.pairs(system), kin, self.properties(system), self.law(system),
            self.terms_record(system, terms), nl.history, st.arrays["wall_history"],
            self.accumulator, loads, self.stats, self.bounds(system), self._chunk_scan, scan)
        return int(k), float(t_new), self.stats, scan

    def euler_free_steps(self, system, terms, dt, k_max, t, t_stop, t_end, eps_end,
                         disp2_limit, overlap_limit, *, skin_margin, onset_margin, min_steps,
                         contact_free, widest, stop_after, land=False):
        """Up to ``k_max`` steps of the contact-aware scheme in one call, in place
        (:func:`~grainflow.backends.cpu.launchers.euler_free_steps`: fixed Euler steps in
        contacts, exact free-flight steps between them, the stops of :meth:`euler_steps`).
        The flight rule's parameters: ``skin_margin``, ``onset_margin``, ``min_steps`` (the
        scheme's), ``contact_free`` (the last evaluation found no contact), ``widest`` [m]
        (the widest skin a flight's list may get), ``stop_after`` (stop after a flight); the
        half skin and |g| come from the system; ``land`` as in :meth:`euler_steps`. Not for
        systems with meshes. Returns (steps,
        new time [s], last step's stats, last step's scan, counts: a dict of ``fixed``
        steps, ``flights``, fixed steps they ``replaced``, ``scans``)."""
        if system.meshes:
            raise ValueError("euler_free_steps: mesh walls need their pass from Python")
        st = system.state
        nl = system.neighbors
        self._every_index(st.n)
        flight = self._flight
        flight[L.FLIGHT_HALF_SKIN] = 0.5 * nl.skin
        flight[L.FLIGHT_GMAG] = float(np.linalg.norm(system.gravity))
        flight[L.FLIGHT_SKIN_MARGIN] = skin_margin
        flight[L.FLIGHT_ONSET_MARGIN] = onset_margin
        flight[L.FLIGHT_MIN_STEPS] = min_steps
        flight[L.FLIGHT_CONTACT_FREE] = 1.0 if contact_free else 0.0
        flight[L.FLIGHT_WIDEST] = widest
        flight[L.FLIGHT_STOP_AFTER] = 1.0 if stop_after else 0.0
        scan = self._euler_scan
        counts = self._flight_counts
        self._clear_pending_loads()
        k, t_new = L.euler_free_steps(
            k_max, t, dt, t_stop, t_end, eps_end, disp2_limit, overlap_limit, bool(land), st.n,
            self.threads, self.pairs(system), self.kinematics(system), self.properties(system),
            self.law(system), self.terms_record(system, terms), nl.history,
            st.arrays["wall_history"], self.accumulator, self.loads(system), self.stats,
            self.bounds(system), self._chunk_scan, scan, nl.x_ref, self._all_index,
            self._free_chunks(system), self._free_scan, flight, counts)
        tally = {"fixed": int(counts[L.COUNT_FIXED]), "flights": int(counts[L.COUNT_FLIGHTS]),
                 "replaced": int(counts[L.COUNT_REPLACED]), "scans": int(counts[L.COUNT_SCANS])}
        return int(k), float(t_new), self.stats, scan, tally

    def free_flight_scan(self, system, terms, kin=None) -> tuple[int, float, float, float]:
        """At ``kin`` (default the committed state), with the neighbour list valid there:
        (pairs and walls touching, earliest predicted contact onset in free flight [s] (0 if
        something touches, inf if nothing can; listed pairs and the analytic walls within
        reach, :func:`~grainflow.backends.cpu.launchers.free_flight_scan`), largest speed
        [m/s], largest displacement from the list's reference positions [m])."""
        kin = self.kinematics(system) if kin is None else kin
        red = self._free_scan
        L.free_flight_scan(self.pairs(system)[:LIST_GEOMETRY], kin, self.properties(system),
                           self.terms_record(system, terms), system.neighbors.x_ref,
                           self._free_chunks(system), red)
        return int(red[0]), float(red[1]), float(np.sqrt(red[2])), float(np.sqrt(red[3]))

    def _free_chunks(self, system) -> np.ndarray:
        rows = system.neighbors.chunk_bounds.shape[0] - 1
        if self._free_res.shape[0] != rows:
            self._free_res = np.zeros((rows, 4))
        return self._free_res

    def empty_stats(self) -> np.ndarray:
        """Statistics of a step without any contact (a free-flight step): zeros."""
        if self._empty_stats.shape != self.stats.shape:
            self._empty_stats = np.zeros_like(self.stats)
        return self._empty_stats

    @staticmethod
    def contact_count(stats: np.ndarray) -> int:
        """Pair and wall contacts of a statistics array (mesh contacts included, merged)."""
        return int(stats[:, L.STAT_CONTACTS].sum() + stats[:, L.STAT_WALL_CONTACTS].sum())

    def ballistic_step(self, system, terms, dt, out: tuple, loads: tuple,
                       idx: np.ndarray | None = None) -> np.ndarray:
        """The exact free flight over dt [s] under gravity of every particle (or of the
        indices ``idx``) from the committed state into ``out`` (loads m g into ``loads``);
        the caller has established that they touch nothing within dt
        (:meth:`free_flight_scan`, :meth:`mark_active`). Returns the scan (as
        :meth:`euler_step`'s, over those particles)."""
        st = system.state
        if idx is None:
            idx = self._every_index(st.n)
        scan = self._euler_scan
        L.ballistic_pass(idx, self.threads, self.kinematics(system), self.properties(system),
                         self.terms_record(system, terms), dt, loads, self.bounds(system), out,
                         self._chunk_scan, scan)
        return scan

    def _every_index(self, n: int) -> np.ndarray:
        """0 .. n - 1 as int64 (cached): the index set of a pass over every particle."""
        if self._all_index.shape[0] != n:
            self._all_index = np.arange(n, dtype=np.int64)
        return self._all_index

    def mesh_gaps(self, system, reach: float) -> np.ndarray:
        """Each particle's gap [m] to the nearest mesh triangle (centre distance less its
        radius; <= 0: touching), inf where no triangle is within ``reach`` [m] of its
        surface (the meshes' grids are coarsened to list every triangle within at least
        r_max + ``reach``; :func:`~grainflow.backends.cpu.mesh_launchers.mesh_gaps`).
        Backend scratch, valid until the next call."""
        st = system.state
        if self._gaps.shape[0] != st.n:
            self._gaps = np.empty(st.n)
        out = self._gaps
        out[:] = np.inf
        if st.n == 0:
            return out
        cell = float(st.radius[: st.n].max()) + float(reach)
        for mesh in system.meshes:
            arrays = mesh.kernel_arrays(max(cell, getattr(mesh, "_cell_size", None) or 0.0))
            mesh_gaps(st.n, self.threads, st.x, st.radius, arrays.tri_xyz, arrays.grid_origin,
                      arrays.grid_cell, arrays.grid_shape, arrays.cell_start,
                      arrays.cell_triangles, out)
        return out

    def multirate_substeps_with_meshes(self, system, terms, dt, n_sub, active, idx):
        """:meth:`multirate_substeps` for a system with (static) mesh walls: each sub-step
        from Python, the mesh pass of the active particles (:meth:`_mesh_pass` with ``idx``)
        between the pair pass and the particle pass, as a full evaluation orders them, the
        mesh springs double-buffered by swapping after each sub-step. The inactive
        particles' mesh slots must be empty in both buffers (the scheme resets them: they
        touch no mesh). Returns the same (last sub-step's stats, totals)."""
        st = system.state
        arr = st.arrays
        nl = system.neighbors
        pairs = self.pairs(system, active, idx)
        kin, props, law = self.kinematics(system), self.properties(system), self.law(system)
        record = self.terms_record(system, terms)
        loads, bounds = self.loads(system), self.bounds(system)
        totals = self._multirate_totals
        totals[:] = 0.0
        rows = system.wall_rows
        v = slice(COL_VELOCITY, COL_VELOCITY + 3)
        p = slice(COL_POINT, COL_POINT + 3)
        moving = [k for k in range(rows.shape[0]) if rows[k, v].any()]
        for _ in range(int(n_sub)):
            self._mark_pending()
            L.pair_forces(pairs, kin, props, law, nl.history, nl.history, dt, self.accumulator,
                          self.stats)
            self._mesh_pass(system, dt, kin, idx)
            L.euler_pass_subset(idx, self.threads, kin, props, law, record,
                                arr["wall_history"], arr["wall_history"], dt, self.accumulator,
                                loads, self.stats, bounds, kin, self._chunk_scan,
                                self._euler_scan)
            self._particle_stage_done()
            arr["mesh_history"], self.mesh_history_next = (self.mesh_history_next,
                                                           arr["mesh_history"])
            for k in moving:            # launchers.advance_wall_rows' sums
                rows[k, p] = rows[k, p] + dt * rows[k, v]
            red = self._euler_scan
            totals[0] = max(totals[0], red[0])
            for k in range(1, 4):
                if red[k] > 0.0:
                    totals[k] = 1.0
            self._merge_mesh_stats(system, self.stats)
            totals[4] = max(totals[4], float(self.stats[:, L.STAT_MAX_OVERLAP].max()))
        return self.stats, totals

    def mark_active(self, system, terms, horizon: float, gap: float) -> np.ndarray:
        """The active set of a multirate coarse step (:func:`~grainflow.backends.cpu.
        launchers.mark_active`) at the committed state: an int8 mask (n,) (backend scratch,
        valid until the next call) of the particles that touch something now or can come
        within the contact distance plus ``gap`` [m] of a listed partner or a wall within
        ``horizon`` [s] in free flight, and both ends of every such pair; the springs of
        pairs and plane walls not touching now are reset (as any evaluation would). The
        same pass marks the particles touching something now: :meth:`last_touching`."""
        n = system.state.n
        if self._active.shape[0] != n:
            self._active = np.zeros(n, dtype=np.int8)
            self._touching = np.zeros(n, dtype=np.int8)
        flags = self._active
        flags[:] = 0
        self._touching[:] = 0
        L.mark_active(self.pairs(system)[:LIST_GEOMETRY], self.kinematics(system),
                      self.properties(system),
                      self.terms_record(system, terms), float(horizon), float(gap), flags,
                      self._touching, system.neighbors.history,
                      system.state.arrays["wall_history"], system.neighbors.x_ref,
                      self._free_chunks(system), self._mark_red)
        return flags

    def grow_active(self, system, flags: np.ndarray, horizon: float, gap: float):
        """Close the active set ``flags`` (int8 (n,), changed in place: see
        :func:`~grainflow.backends.cpu.launchers.grow_active`) over the list with ``gap``
        [m] and ``horizon`` [s]; returns (flags, sorted active indices, the others) (int64
        index arrays: backend scratch, valid until the next call). The list's reverse index
        (each particle's slots as a partner: ``NeighborList.reverse_index``) is built once
        per list layout."""
        nl = system.neighbors
        n = system.state.n
        if self._queue.shape[0] != n:
            self._queue = np.empty(n, dtype=np.int64)
            self._idx = np.empty(n, dtype=np.int64)
            self._rest = np.empty(n, dtype=np.int64)
        st = system.state
        na = L.grow_active(flags, self._queue, self._idx, self._rest, nl.start, nl.partners,
                           nl.images, nl.shifts, *nl.reverse_index(), st.x, st.v, st.radius,
                           float(horizon), float(gap))
        return flags, self._idx[:na], self._rest[: n - na]

    def last_touching(self) -> np.ndarray:
        """The int8 mask (n,) of the particles that touched a partner or a wall at the last
        :meth:`mark_active` (backend scratch, valid until the next call)."""
        return self._touching

    def last_mark_motion(self) -> tuple[float, float]:
        """(largest speed [m/s], largest displacement from the list reference [m]) that the
        last :meth:`mark_active` saw."""
        return float(np.sqrt(self._mark_red[0])), float(np.sqrt(self._mark_red[1]))

    def _cluster_partition(self, system, active, idx, balanced=True):
        """The active set's clusters dealt to the chunks (:func:`~grainflow.backends.cpu.
        cluster_launchers.cluster_partition`): (order, cuts, position, local_start), or None
        where ``balanced`` and the heaviest chunk would carry more than ``BALANCE_LIMIT``
        times the mean and ``EXCESS_LIMIT`` more than it (one cluster holding most of a
        large active set's work)."""
        nl = system.neighbors
        n = system.state.n
        scratch = self._cluster_scratch
        position = scratch.position(n)
        local_start = scratch.local_start(idx.shape[0])
        order, cuts = scratch.partition(idx.shape[0])
        heaviest, mean = C.cluster_partition(active, idx, nl.start, nl.partners,
                                             self.threads, position, order, cuts,
                                             local_start)
        if (balanced and heaviest > C.BALANCE_LIMIT * mean
                and heaviest - mean > C.EXCESS_LIMIT):
            return None
        return order, cuts, position, local_start

    def multirate_substeps(self, system, terms, dt, n_sub, active, idx):
        """``n_sub`` Euler sub-steps of dt [s] of the active particles (mask ``active``,
        indices ``idx``), in place, springs of active pairs and of active particles' walls
        advanced in place (:func:`~grainflow.backends.cpu.launchers.multirate_substeps`).
        Not for systems with meshes. Returns (last sub-step's stats, totals: largest squared
        displacement [m^2], non-finite, outside, watch-plane flags, largest overlap /
        diameter)."""
        if system.meshes:
            raise ValueError("multirate_substeps: mesh walls need their pass from Python")
        st = system.state
        self._clear_pending_loads()
        if self.substeps_path not in SUBSTEP_PATHS:
            raise ValueError(f"substeps_path: expected one of {SUBSTEP_PATHS}, got "
                             f"{self.substeps_path!r}")
        if self.substeps_path != "regions" and not system.walls_moving:
            dealt = self._cluster_partition(system, active, idx,
                                            balanced=self.substeps_path == "auto")
            if dealt is not None:
                kin, props = self.kinematics(system), self.properties(system)
                record, bounds = self.terms_record(system, terms), self.bounds(system)
                variant = self._pair_variant(system)
                local = self._cluster_scratch.records(system, kin, props, record, bounds,
                                                      variant, *dealt)
                self._mark_pending("clusters")
                C.cluster_substeps(int(n_sub), dt, self.pairs(system, active), kin, props,
                                   self.law(system), record, system.neighbors.history,
                                   st.arrays["wall_history"], self.loads(system), bounds,
                                   *local, self.stats, self._chunk_scan, self._cluster_tally,
                                   self._multirate_totals)
                self._particle_stage_done()
                self.last_substeps_path = "clusters"
                return self.stats, self._multirate_totals
        self.last_substeps_path = "regions"
        self._mark_pending()
        L.multirate_substeps(int(n_sub), dt, self.threads, self.pairs(system, active, idx),
                             self.kinematics(system), self.properties(system),
                             self.law(system), self.terms_record(system, terms),
                             system.neighbors.history, st.arrays["wall_history"],
                             self.accumulator, self.loads(system), self.stats,
                             self.bounds(system), idx, self._chunk_scan, self._euler_scan,
                             self._multirate_totals)
        self._particle_stage_done()
        return self.stats, self._multirate_totals

    def heun_predict(self, system, dt, out, pair_prev, pair_out, wall_prev, wall_out, c):
        """Euler predictor from the committed state and loads into ``out``, and the
        corrector's input springs (module :mod:`grainflow.integrators.adaptive`). Returns the
        largest squared displacement of the prediction from the list reference [m^2]."""
        st = system.state
        nl = system.neighbors
        return L.heun_predict(st.n, self.threads, self.kinematics(system), self.loads(system),
                              self.properties(system), dt, out, nl.x_ref, nl.start, nl.history,
                              pair_prev, pair_out, st.arrays["wall_history"], wall_prev,
                              wall_out, c, self._chunk_disp)

    def heun_correct(self, system, terms, dt, s, trial, trial_loads, pair_in, wall_in, out):
        """Forces at the predicted state ``trial`` with spring step ``s`` [s] (springs from
        ``*_in`` into the scratch) fused with the trapezoidal corrector of step dt [s] into
        ``out``. Returns (stats, reduced scan: see ``launchers.heun_correct``)."""
        st = system.state
        nl = system.neighbors
        stats = self._pair_stage(system, terms, s, trial, pair_in, nl.history_next)
        red = self._heun_scan
        L.heun_correct(st.n, self.threads, trial, self.properties(system), self.law(system),
                       self.terms_record(system, terms), wall_in, self.wall_history_next, s,
                       self.accumulator, trial_loads, stats, self.kinematics(system),
                       self.loads(system), dt, out, self.bounds(system), self._chunk_scan, red)
        self._particle_stage_done()
        self._merge_mesh_stats(system, stats)
        return stats, red

    def commit_springs(self, system) -> None:
        """Make the springs of the last force evaluation current (swaps)."""
        system.neighbors.commit_history()
        arr = system.state.arrays
        arr["wall_history"], self.wall_history_next = (self.wall_history_next,
                                                       arr["wall_history"])
        if system.meshes:
            arr["mesh_history"], self.mesh_history_next = (self.mesh_history_next,
                                                           arr["mesh_history"])

    # -- meshes ----------------------------------------------------------------------------------
    def _mesh_pass(self, system, dt, kin, idx=None) -> None:
        """Mesh-wall contacts of every particle (or of the indices ``idx``) added into the
        first pair buffer (so the particle pass sums them; its block mask then covers every
        particle), springs from the committed ``mesh_history`` into the scratch copy."""
        st = system.state
        self._mesh_stats[:] = 0.0
        if st.n == 0:
            return
        if idx is None:
            idx = self._every_index(st.n)
        self.buffer_blocks[0] = -1                     # every block
        cell = float(st.radius.max())
        hist_in = st.arrays["mesh_history"]
        part = self._mesh_part
        for m, mesh in enumerate(system.meshes):
            arrays = mesh.kernel_arrays(max(cell, getattr(mesh, "_cell_size", None) or 0.0))
            sl = slice(m * MESH_SLOTS, (m + 1) * MESH_SLOTS)
            velocity = (np.asarray(mesh.velocity, dtype=np.float64) if system.mesh_moving[m]
                        else np.zeros(3))
            mesh_forces(idx, self.threads, kin[POS], kin[VEL], kin[SPIN], st.radius, st.mass,
                        st.type, system.pw_table, system.contacts.model,
                        system.contacts.wall_material_index(mesh.material), velocity,
                        *arrays, hist_in[:, sl], self.mesh_history_next[:, sl], dt,
                        self.pair_buffer[0], part)
            s = self._mesh_stats
            s[:, MESH_STAT_CONTACTS] += part[:, MESH_STAT_CONTACTS]
            s[:, MESH_STAT_ENERGY] += part[:, MESH_STAT_ENERGY]
            s[:, MESH_STAT_OVERFLOW] += part[:, MESH_STAT_OVERFLOW]
            s[:, MESH_STAT_MAX_OVERLAP] = np.maximum(s[:, MESH_STAT_MAX_OVERLAP],
                                                     part[:, MESH_STAT_MAX_OVERLAP])

    def _merge_mesh_stats(self, system, stats: np.ndarray) -> None:
        """Add the mesh pass's contacts, overlap and energy to the statistics; raise
        :class:`MeshSlotOverflow` if a particle had more mesh contacts than slots."""
        if not system.meshes:
            return
        s = self._mesh_stats
        stats[:, L.STAT_WALL_CONTACTS] += s[:, MESH_STAT_CONTACTS]
        stats[:, L.STAT_ENERGY] += s[:, MESH_STAT_ENERGY]
        stats[:, L.STAT_MAX_OVERLAP] = np.maximum(stats[:, L.STAT_MAX_OVERLAP],
                                                  s[:, MESH_STAT_MAX_OVERLAP])
        if s[:, MESH_STAT_OVERFLOW].sum() > 0:
            raise MeshSlotOverflow(int(s[:, MESH_STAT_OVERFLOW].sum()))

    # -- checks and statistics -----------------------------------------------------------------
    def scan_state(self, system) -> np.ndarray:
        """(nchunks, 2): first non-finite index, first index outside the box, per chunk."""
        st = system.state
        d = system.domain
        found = self._state_scan
        L.scan_state(st.x, st.v, st.n, d.lo_array, d.hi_array, d.periodic_array,
                     self.threads, found)
        return found

    @staticmethod
    def max_overlap(stats: np.ndarray) -> float:
        return float(stats[:, L.STAT_MAX_OVERLAP].max())

    @staticmethod
    def summarize(stats: np.ndarray | None) -> dict:
        """Contact counts, largest overlap / diameter and elastic energy [J] of a statistics
        array (None: before any step)."""
        if stats is None:
            return {"contacts": 0, "wall_contacts": 0, "max_overlap_ratio": 0.0,
                    "elastic_energy": 0.0}
        return {"contacts": int(stats[:, L.STAT_CONTACTS].sum()),
                "wall_contacts": int(stats[:, L.STAT_WALL_CONTACTS].sum()),
                "max_overlap_ratio": float(stats[:, L.STAT_MAX_OVERLAP].max()),
                "elastic_energy": float(stats[:, L.STAT_ENERGY].sum())}

    def nbytes(self) -> int:
        """Bytes of this backend's scratch."""
        return (self.pair_buffer.nbytes + self.wall_history_next.nbytes
                + self.mesh_history_next.nbytes + self.stats.nbytes)
