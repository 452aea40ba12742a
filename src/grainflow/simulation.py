"""The run loop: a soft-sphere DEM simulation scripted from Python.

Run-loop contract (DESIGN.md practice 8). One call of :meth:`Simulation.step` does, in order:

1. ``pre_force`` hooks (insertion, prescribed motion);
2. neighbour check: if the list is invalid or a particle moved more than skin/2, wrap periodic
   positions, check the state, rebuild the list (history carried over by persistent id);
3. force evaluation at the current state (contacts, walls, gravity) with the step's dt
   (the tangential springs are advanced by v_t dt into a scratch copy);
4. integration by the time integrator; state is committed only when it accepts the step
   (the springs by a swap, moving walls advanced, time and step counters increased);
5. the unphysical-state check (NaN, overlap > 50 % of a diameter, particle outside the
   domain), which raises :class:`SimulationError`;
6. ``post_step`` hooks (monitors, output, reordering), each on its own trigger.

dt is an explicit input of each step (DESIGN.md practice 5); by default it is the shortest
collision time of all particle-particle and particle-wall pairs divided by ``tcoll_ratio``
(MFiX's DTSOLID rule, default 50).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numba
import numpy as np

from .geometry.domain import Domain
from .geometry.mesh import MeshWall
from .geometry.walls import WALL_ROW, PlaneWall, RevolvedWall, mark_joined_rims
from .kernels.cpu_mesh import (MESH_N_STATS, MESH_STAT_CONTACTS, MESH_STAT_ENERGY,
                               MESH_STAT_MAX_OVERLAP, MESH_STAT_OVERFLOW, mesh_forces)
from .kernels.mesh_body import MESH_SLOTS
from .integrators.symplectic_euler import forces_euler_and_scan
from .kernels.cpu_forces import (
    MAX_OVERLAP_RATIO, N_STATS, STAT_CONTACTS, STAT_ENERGY, STAT_MAX_OVERLAP, STAT_WALL_CONTACTS,
    pair_forces, particle_forces, scan_state,
)
from .materials import ContactModel, Material
from .neighbors.verlet import NeighborList
from .state import FieldSpec, ParticleState, core_schema



MESH_HISTORY_FIELD = FieldSpec(
    "mesh_history", np.float64, ("n_mesh_slots", 4), -1.0, unit="m",
    doc="mesh contact slots: (feature key, tangential spring[3]); key -1 = empty")
"""Registered only by simulations with triangle-mesh walls."""


class _MeshPosition:
    """Checkpoint adapter: the position of a (possibly moving) mesh wall."""

    def __init__(self, mesh):
        self.mesh = mesh

    def state_dict(self) -> dict:
        return {"first_vertex": [float(c) for c in self.mesh.vertices[0]]}

    def load_state_dict(self, d: dict) -> None:
        self.mesh.translate(np.asarray(d["first_vertex"]) - self.mesh.vertices[0])


class SimulationError(RuntimeError):
    """The run reached an unphysical state; the message names the particle, time and cause."""


@dataclass
class Hook:
    """A callable ``fn(sim)`` run at ``stage`` ("pre_force" or "post_step") every ``every_steps``
    steps or every ``every_time`` seconds of simulated time (whichever is given)."""

    fn: Callable[["Simulation"], None]
    stage: str = "post_step"
    every_steps: int | None = None
    every_time: float | None = None
    next_time: float = field(default=0.0)

    def due(self, sim: "Simulation") -> bool:
        if self.every_steps is not None:
            return sim.step_count % self.every_steps == 0
        if self.every_time is not None:
            if sim.time >= self.next_time - 1e-12 * max(1.0, abs(self.next_time)):
                while self.next_time <= sim.time + 1e-12 * max(1.0, abs(sim.time)):
                    self.next_time += self.every_time
                return True
            return False
        return True


class Simulation:
    """A DEM simulation of spheres in a box with plane walls.

    Parameters: ``domain`` (:class:`Domain`), ``materials`` (particle materials, their order
    gives the type index), ``contacts`` (:class:`ContactModel`), ``gravity`` [m/s^2], ``walls``
    (plane walls), ``skin`` [m] (default 0.1 x the largest diameter), ``dt`` [s] (fixed step;
    default: min collision time / ``tcoll_ratio``), ``threads`` (Numba threads; default all),
    ``impact_speed`` [m/s] (Hertz only: the speed at which the collision time is evaluated;
    default twice the largest particle speed, at least 1 m/s), ``seed`` (of :attr:`rng`).
    """

    def __init__(self, domain: Domain, materials: list[Material], contacts: ContactModel,
                 gravity=(0.0, 0.0, 0.0), walls: list[PlaneWall] = (), skin: float | None = None,
                 dt: float | None = None, tcoll_ratio: float = 50.0, threads: int | None = None,
                 impact_speed: float | None = None, seed: int = 0):
        if not materials:
            raise ValueError("materials: at least one particle material is needed")
        names = [m.name for m in materials]
        if len(set(names)) != len(names):
            raise ValueError(f"materials: names must be unique, got {names}")
        if dt is not None and not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be > 0 s, got {dt}")
        if not tcoll_ratio > 0:
            raise ValueError(f"tcoll_ratio: must be > 0, got {tcoll_ratio}")
        self.domain = domain
        self.materials = list(materials)
        self.contacts = contacts
        self.gravity = np.asarray(gravity, dtype=np.float64)
        for k, w in enumerate(walls):
            if not isinstance(w, (PlaneWall, RevolvedWall, MeshWall)):
                raise TypeError(f"walls[{k}]: expected PlaneWall, RevolvedWall or MeshWall, got "
                                f"{type(w).__name__}")
        self.walls = [w for w in walls if not isinstance(w, MeshWall)]
        """The analytic walls (planes, surfaces of revolution), in kernel-row order."""
        self.meshes = [w for w in walls if isinstance(w, MeshWall)]
        """The triangle-mesh walls; each has MESH_SLOTS contact slots per particle."""
        mark_joined_rims(self.walls)
        self.components: dict = {}
        """Named run-time components with state (sources, outlets, moving meshes): objects
        with ``state_dict()`` -> JSON-able dict and ``load_state_dict(d)``, checkpointed."""
        for k, m in enumerate(self.meshes):
            self.components[f"mesh:{m.name or k}"] = _MeshPosition(m)
        self.user_skin = skin
        self.fixed_dt = dt
        self.tcoll_ratio = float(tcoll_ratio)
        self.impact_speed = impact_speed
        self.rng = np.random.default_rng(seed)
        """Random generator for run-time randomness (sources); its state is checkpointed."""
        if threads is not None:
            numba.set_num_threads(int(threads))
        self.threads = numba.get_num_threads()
        self.pp_table, self.pw_table = contacts.tables(self.materials)
        self.wall_rows = np.array([w.row(contacts.wall_material_index(w.material))
                                   for w in self.walls]).reshape(len(self.walls), WALL_ROW)
        schema = core_schema()
        if self.meshes:
            schema.register(MESH_HISTORY_FIELD)
        self.state = ParticleState(schema, 0, dims={"n_walls": len(self.walls),
                                                    "n_mesh_slots": MESH_SLOTS * len(self.meshes)})
        self._mesh_history_next = np.zeros((0, MESH_SLOTS * len(self.meshes), 4))
        self._mesh_moving = [False] * len(self.meshes)
        self._mesh_stats = np.zeros((self.threads, MESH_N_STATS))
        self.neighbors = NeighborList(skin if skin is not None else 1.0)
        self.time = 0.0
        self.step_count = 0
        self.force_evaluations = 0
        self.hooks: list[Hook] = []
        self._stats = np.zeros((self.threads, N_STATS))
        self._pair_buffer = np.zeros((self.threads, 0, 6))
        self._wall_history_next = np.zeros((0, len(self.walls), 3))
        self._dt_cache: float | None = None
        self._last_dt: float | None = None
        self._last_stats: np.ndarray | None = None
        self._list_still_valid = False
        self.added_count = 0
        self.added_mass = 0.0
        self.removed_count = 0
        self.removed_mass = 0.0
        """Particles (and their mass [kg]) ever added and removed: the mass balance is
        ``state.n == added_count - removed_count``."""
        self._expected_radii: dict[int, list[float]] = {}
        self.integrator = None
        self.reorderer = None
        """The spatial-reordering hook installed by :func:`grainflow.ordering.install`, if any."""
        """Optional integrator object with ``step()``, ``run(time=, steps=)`` and
        ``diagnostics()`` (e.g. :class:`~grainflow.integrators.adaptive.AdaptiveIntegrator`);
        when set, :meth:`step` and :meth:`run` delegate to it (it chooses dt)."""

    # -- particles --------------------------------------------------------------------------
    def material_index(self, name: str) -> int:
        for k, m in enumerate(self.materials):
            if m.name == name:
                return k
        raise ValueError(f"material '{name}' is not defined (known: "
                         f"{', '.join(m.name for m in self.materials)})")

    def add_particles(self, positions, radius, material: str | None = None, velocities=None,
                      omega=None) -> np.ndarray:
        """Add spheres at ``positions`` [m] (n, 3) with ``radius`` [m] (scalar or (n,)) of the
        named material (default: the first). Returns their persistent ids."""
        x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        n = x.shape[0]
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,)).copy()
        if np.any(~np.isfinite(r)) or np.any(r <= 0):
            raise ValueError("add_particles: every radius must be > 0 m")
        if np.any(~np.isfinite(x)):
            raise ValueError("add_particles: positions must be finite")
        t = self.material_index(material) if material is not None else 0
        m = self.materials[t].density * 4.0 / 3.0 * np.pi * r ** 3
        values = {"x": x, "radius": r, "type": np.full(n, t, np.int32), "mass": m,
                  "inertia": 0.4 * m * r ** 2}
        if velocities is not None:
            values["v"] = np.asarray(velocities, dtype=np.float64).reshape(n, 3)
        if omega is not None:
            values["omega"] = np.asarray(omega, dtype=np.float64).reshape(n, 3)
        ids = self.state.append(values, n)
        self.added_count += n
        self.added_mass += float(m.sum())
        self._resize_scratch()
        self.neighbors.invalidate()
        self._dt_cache = None
        return ids

    def expect_particles(self, radius: float, material: str | None = None) -> None:
        """Declare that particles of ``radius`` [m] and ``material`` will be inserted later
        (by a source), so the default dt accounts for them before they exist."""
        t = self.material_index(material) if material is not None else 0
        self._expected_radii.setdefault(t, []).append(float(radius))
        self._dt_cache = None

    def remove_particles(self, mask_remove: np.ndarray) -> int:
        """Remove the particles where ``mask_remove`` is True; returns how many. The
        neighbour list stays valid (no rebuild is forced), the removed count and mass are
        added to :attr:`removed_count` / :attr:`removed_mass`."""
        mask_remove = np.asarray(mask_remove, dtype=bool)
        count = int(mask_remove.sum())
        if count == 0:
            return 0
        self.removed_count += count
        self.removed_mass += float(self.state.mass[mask_remove].sum())
        self.state.keep(~mask_remove)
        self._resize_scratch()
        self.neighbors.remove(~mask_remove, self.threads)
        return count

    def permute(self, perm: np.ndarray) -> None:
        """Reorder particle memory (new index k holds old index perm[k]); physics unchanged.
        A valid neighbour list is renumbered with the particles (no rebuild)."""
        self.state.permute(perm)
        self.neighbors.permute(perm, self.threads)

    def _resize_scratch(self) -> None:
        n = self.state.n
        self._pair_buffer = np.zeros((self.threads, n, 6))
        self._wall_history_next = np.zeros((n, len(self.walls), 3))
        if self.meshes:
            self._mesh_history_next = np.full((n, MESH_SLOTS * len(self.meshes), 4), -1.0)

    # -- time step -------------------------------------------------------------------------
    @property
    def skin(self) -> float:
        """Neighbour skin [m]: the user's, else 0.1 x the largest diameter (of the particles
        present and of those declared by :meth:`expect_particles`)."""
        if self.user_skin is not None:
            return float(self.user_skin)
        radii = [r for rs in self._expected_radii.values() for r in rs]
        if self.state.n:
            radii.append(float(self.state.radius.max()))
        return 0.1 * 2.0 * max(radii) if radii else 1.0

    def collision_times(self) -> dict[str, float]:
        """Collision time [s] of every pp and pw pair type present (smallest particle of each)."""
        st = self.state
        nt = len(self.materials)
        min_mass = np.zeros(nt)
        min_radius = np.zeros(nt)
        for t in range(nt):
            sel = st.type == t
            if np.any(sel):
                min_mass[t] = st.mass[sel].min()
                min_radius[t] = st.radius[sel].min()
            for rt in self._expected_radii.get(t, ()):      # particles sources will insert
                mt = self.materials[t].density * 4.0 / 3.0 * np.pi * rt ** 3
                if min_mass[t] == 0 or mt < min_mass[t]:
                    min_mass[t], min_radius[t] = mt, rt
        speed = self.impact_speed
        if speed is None:
            vmax = float(np.sqrt((st.v ** 2).sum(1)).max()) if st.n else 0.0
            speed = max(2.0 * vmax, 1.0)
        return self.contacts.collision_times(self.materials, min_mass, min_radius, speed,
                                             with_walls=bool(self.walls or self.meshes))

    @property
    def dt(self) -> float:
        """Default step [s]: the fixed dt if given, else min collision time / tcoll_ratio."""
        if self.fixed_dt is not None:
            return self.fixed_dt
        if self._dt_cache is None:
            times = self.collision_times()
            if not times:
                raise ValueError("dt: no particles yet, so no collision time to derive dt from")
            self._dt_cache = min(times.values()) / self.tcoll_ratio
        return self._dt_cache

    # -- the step ------------------------------------------------------------------------------
    def add_hook(self, fn, stage: str = "post_step", every_steps: int | None = None,
                 every_time: float | None = None) -> Hook:
        if stage not in ("pre_force", "post_step"):
            raise ValueError(f"hook stage must be 'pre_force' or 'post_step', got {stage!r}")
        next_time = self.time
        if every_time is not None and self.time > 0:
            # keep the t = k * every_time grid of an uninterrupted run (restarts)
            tol = 1e-12 * max(1.0, abs(self.time))
            next_time = every_time * (math.floor((self.time + tol) / every_time) + 1)
        hook = Hook(fn, stage, every_steps, every_time, next_time=next_time)
        self.hooks.append(hook)
        return hook

    def _run_hooks(self, stage: str) -> None:
        for h in self.hooks:
            if h.stage == stage and h.due(self):
                h.fn(self)

    @property
    def rebuild_due(self) -> bool:
        """True when the coming step rebuilds the neighbour list (list invalid, or the last
        step's scan found a displacement above skin/2); reordering hooks permute then."""
        return (not self.neighbors.valid) or (not self._list_still_valid)

    def ensure_neighbors(self, known_valid: bool = False) -> None:
        """Rebuild the neighbour list if it is invalid or the skin criterion is violated
        (``known_valid``: the caller has just checked the displacements)."""
        st = self.state
        if known_valid and self.neighbors.valid and st.n == self.neighbors.x_ref.shape[0]:
            return
        if not self.neighbors.needs_rebuild(st.x, self.threads):
            return
        self.check_state()
        self.domain.wrap(st.x)
        self.neighbors.build(st.x, st.radius, st.id, self.domain.lo_array, self.domain.length,
                             self.domain.periodic_array, self.threads, skin=self.skin)

    def compute_forces(self, dt: float, x=None, v=None, omega=None, force=None, torque=None,
                       history_out=None, wall_history_out=None, history_in=None,
                       wall_history_in=None) -> np.ndarray:
        """Evaluate contact, wall and gravity forces at (x, v, omega) (default: the state) into
        ``force`` / ``torque`` (default ``state.force`` / ``state.torque``).

        The springs are read from the committed history and, advanced by v_t dt, written to
        ``history_out`` / ``wall_history_out`` (default: the scratch arrays that
        :meth:`commit_springs` makes current). Nothing committed is modified, so a caller may
        evaluate forces at a trial state and discard them. ``history_in`` / ``wall_history_in``
        replace the committed springs as the input (the adaptive corrector's half-advanced
        springs). Returns the per-chunk statistics."""
        st = self.state
        x = st.x if x is None else x
        v = st.v if v is None else v
        omega = st.omega if omega is None else omega
        force = st.force if force is None else force
        torque = st.torque if torque is None else torque
        nl = self.neighbors
        history_out = nl.history_next if history_out is None else history_out
        wall_out = self._wall_history_next if wall_history_out is None else wall_history_out
        hist_in = nl.history if history_in is None else history_in
        wall_in = st.wall_history if wall_history_in is None else wall_history_in
        stats = self._pair_pass(dt, x, v, omega, hist_in, history_out)
        particle_forces(st.n, self.threads, x, v, omega, st.radius, st.mass, st.type,
                        self.pw_table, self.contacts.model, self.wall_rows, wall_in, wall_out,
                        self.gravity, dt, self._pair_buffer, force, torque, stats)
        self._merge_mesh_stats(stats)
        self.force_evaluations += 1
        return stats

    def _pair_pass(self, dt, x, v, omega, history_in, history_out) -> np.ndarray:
        """The pair half of the force evaluation into the per-thread buffers; returns stats."""
        st = self.state
        nl = self.neighbors
        pair_forces(nl.chunk_bounds, x, v, omega, st.radius, st.mass, st.type, self.pp_table,
                    self.contacts.model, nl.shifts, nl.partners, nl.images, nl.count,
                    history_in, history_out, dt, self._pair_buffer, self._stats)
        if self.meshes:
            self._mesh_pass(dt, x, v, omega)
        return self._stats

    def _mesh_pass(self, dt, x, v, omega) -> None:
        """Mesh-wall contacts added into the first pair buffer (so the particle pass sums
        them), springs from the committed ``mesh_history`` into the scratch copy."""
        st = self.state
        if st.n == 0:
            return
        cell = float(st.radius.max())
        hist_in = st.arrays["mesh_history"]
        self._mesh_stats[:] = 0.0
        part = np.zeros((self.threads, MESH_N_STATS))
        for m, mesh in enumerate(self.meshes):
            arrays = mesh.kernel_arrays(max(cell, getattr(mesh, "_cell_size", None) or 0.0))
            sl = slice(m * MESH_SLOTS, (m + 1) * MESH_SLOTS)
            velocity = (np.asarray(mesh.velocity, dtype=np.float64) if self._mesh_moving[m]
                        else np.zeros(3))
            mesh_forces(st.n, self.threads, x, v, omega, st.radius, st.mass, st.type,
                        self.pw_table, self.contacts.model,
                        self.contacts.wall_material_index(mesh.material), velocity,
                        *arrays, hist_in[:, sl],
                        self._mesh_history_next[:, sl], dt, self._pair_buffer[0], part)
            s = self._mesh_stats
            s[:, MESH_STAT_CONTACTS] += part[:, MESH_STAT_CONTACTS]
            s[:, MESH_STAT_ENERGY] += part[:, MESH_STAT_ENERGY]
            s[:, MESH_STAT_OVERFLOW] += part[:, MESH_STAT_OVERFLOW]
            s[:, MESH_STAT_MAX_OVERLAP] = np.maximum(s[:, MESH_STAT_MAX_OVERLAP],
                                                     part[:, MESH_STAT_MAX_OVERLAP])

    def _merge_mesh_stats(self, stats: np.ndarray) -> None:
        """Add the mesh pass's contacts, overlap and energy to the force statistics; raise if a
        particle had more simultaneous mesh contacts than it has slots."""
        if not self.meshes:
            return
        s = self._mesh_stats
        stats[:, STAT_WALL_CONTACTS] += s[:, MESH_STAT_CONTACTS]
        stats[:, STAT_ENERGY] += s[:, MESH_STAT_ENERGY]
        stats[:, STAT_MAX_OVERLAP] = np.maximum(stats[:, STAT_MAX_OVERLAP],
                                                s[:, MESH_STAT_MAX_OVERLAP])
        if s[:, MESH_STAT_OVERFLOW].sum() > 0:
            raise SimulationError(
                f"{int(s[:, MESH_STAT_OVERFLOW].sum())} mesh contacts beyond the {MESH_SLOTS} "
                f"slots per particle and mesh at t = {self.time:.6g} s (step "
                f"{self.step_count}): a particle touches more than {MESH_SLOTS} mesh features "
                f"at once (a mesh much finer than the particles, or a deep overlap). "
                f"Coarsen the mesh or reduce dt.")

    def commit_springs(self) -> None:
        """Make the springs of the last force evaluation current (after an accepted step)."""
        self.neighbors.commit_history()
        st = self.state
        st.arrays["wall_history"], self._wall_history_next = (self._wall_history_next,
                                                              st.arrays["wall_history"])
        if self.meshes:
            st.arrays["mesh_history"], self._mesh_history_next = (self._mesh_history_next,
                                                                  st.arrays["mesh_history"])

    def sync_wall_velocities(self) -> None:
        """Set each moving wall's (and mesh's) velocity for the coming step: its ``velocity``
        once ``time`` >= its ``motion_start``, zero before (a gate that opens at a set time)."""
        tol = 1e-12 * max(1.0, abs(self.time))
        revolved_moving = False
        for k, w in enumerate(self.walls):
            if any(w.velocity):
                active = self.time >= getattr(w, "motion_start", 0.0) - tol
                self.wall_rows[k, 6:9] = w.velocity if active else (0.0, 0.0, 0.0)
                revolved_moving |= active and isinstance(w, RevolvedWall)
        self._mesh_moving = [bool(any(m.velocity))
                             and self.time >= getattr(m, "motion_start", 0.0) - tol
                             for m in self.meshes]
        if revolved_moving:          # joints of moving surfaces of revolution may open
            mark_joined_rims(self.walls)
            for k, w in enumerate(self.walls):
                if isinstance(w, RevolvedWall):
                    self.wall_rows[k, 15] = w.row(0)[15]

    def _advance_walls(self, dt: float) -> None:
        for k, w in enumerate(self.walls):
            if self.wall_rows[k, 6:9].any():
                w.point = tuple(np.asarray(w.point) + dt * self.wall_rows[k, 6:9])
                self.wall_rows[k, 0:3] = w.point
        for m, moving in zip(self.meshes, self._mesh_moving):
            if moving:
                m.translate(dt * np.asarray(m.velocity))

    def step(self, dt: float | None = None) -> None:
        """Advance by one symplectic Euler step of ``dt`` [s] (default :attr:`dt`), or by one
        accepted step of :attr:`integrator` when one is set (dt is then its choice)."""
        if self.integrator is not None:
            if dt is not None:
                raise ValueError("step: dt is chosen by sim.integrator; set sim.integrator = "
                                 "None for fixed steps")
            self.integrator.step()
            return
        dt = self.dt if dt is None else float(dt)
        st = self.state
        self._run_hooks("pre_force")
        self.sync_wall_velocities()
        self.ensure_neighbors(known_valid=self._list_still_valid)
        # forces at x^n (pair pass, then per particle: sum, walls, gravity) fused with the
        # Euler update and the scan; same arithmetic as compute_forces + euler_particle
        nl = self.neighbors
        stats = self._pair_pass(dt, st.x, st.v, st.omega, nl.history, nl.history_next)
        scan = forces_euler_and_scan(st.n, self.threads, st.x, st.v, st.omega, st.radius,
                                     st.mass, st.inertia, st.type, self.pw_table,
                                     self.contacts.model, self.wall_rows, st.wall_history,
                                     self._wall_history_next, self.gravity, dt,
                                     self._pair_buffer, st.force, st.torque, stats, nl.x_ref,
                                     self.domain.lo_array, self.domain.hi_array,
                                     self.domain.periodic_array)
        self._merge_mesh_stats(stats)
        self.force_evaluations += 1
        self.commit_springs()
        self._advance_walls(dt)
        self.time += dt
        self.step_count += 1
        self._last_stats = stats.copy()
        self._last_dt = dt
        self._list_still_valid = bool(scan[:, 0].max() <= (0.5 * self.neighbors.skin) ** 2)
        if (scan[:, 1:] >= 0).any() or stats[:, STAT_MAX_OVERLAP].max() > MAX_OVERLAP_RATIO:
            self.check_state(stats)
        self._run_hooks("post_step")

    def run(self, time: float | None = None, steps: int | None = None,
            dt: float | None = None) -> None:
        """Advance for a simulated ``time`` [s] (number of steps rounded up) or ``steps`` steps."""
        if (time is None) == (steps is None):
            raise ValueError("run: give exactly one of time=... [s] or steps=...")
        if self.integrator is not None:
            if dt is not None:
                raise ValueError("run: dt is chosen by sim.integrator")
            self.integrator.run(time=time, steps=steps)
            return
        dt = self.dt if dt is None else float(dt)
        if steps is None:
            if not time >= 0:
                raise ValueError(f"run: time must be >= 0 s, got {time}")
            steps = int(math.ceil(time / dt - 1e-9))
        for _ in range(int(steps)):
            self.step(dt)

    # -- checks and diagnostics ------------------------------------------------------------------
    def check_state(self, stats: np.ndarray | None = None) -> None:
        """Raise :class:`SimulationError` on NaN, excessive overlap or a particle outside the
        non-periodic extent of the domain, naming the particle, the time and the likely cause."""
        st = self.state
        if st.n == 0:
            return
        found = scan_state(st.x, st.v, st.n, self.domain.lo_array, self.domain.hi_array,
                           self.domain.periodic_array, self.threads)
        if np.all(found < 0) and (stats is None
                                  or stats[:, STAT_MAX_OVERLAP].max() <= MAX_OVERLAP_RATIO):
            return
        hint = self._dt_hint()
        bad = found[:, 0][found[:, 0] >= 0]
        if bad.size:
            i = int(bad.min())
            raise SimulationError(
                f"particle id {int(st.id[i])} has a non-finite position or velocity at "
                f"t = {self.time:.6g} s (step {self.step_count}). {hint}")
        out = found[:, 1][found[:, 1] >= 0]
        if out.size:
            i = int(out.min())
            raise SimulationError(
                f"particle id {int(st.id[i])} left the domain at t = {self.time:.6g} s "
                f"(step {self.step_count}) at x = {np.array2string(st.x[i], precision=4)} m; "
                f"the domain is {self.domain.lo} .. {self.domain.hi} m and not periodic there. "
                f"Bound it with walls, or: {hint}")
        if stats is not None and stats[:, STAT_MAX_OVERLAP].max() > MAX_OVERLAP_RATIO:
            ratio = float(stats[:, STAT_MAX_OVERLAP].max())
            i = self._most_overlapped()
            raise SimulationError(
                f"overlap of {100 * ratio:.0f} % of a diameter (limit "
                f"{100 * MAX_OVERLAP_RATIO:.0f} %) at particle id {int(st.id[i])}, "
                f"t = {self.time:.6g} s (step {self.step_count}). {hint}")

    def _dt_hint(self) -> str:
        try:
            tc = min(self.collision_times().values())
            dt = self._last_dt if self._last_dt is not None else self.dt
            return (f"Likely cause: dt = {dt:.3g} s is {dt / tc:.3g} x the shortest collision "
                    f"time t_c = {tc:.3g} s; dt too large for k_n (use dt <= t_c / 10, "
                    f"tcoll_ratio >= 10), or impacts too fast for k_n (stiffen k_n).")
        except ValueError:
            return "Likely cause: dt too large for k_n."

    def _most_overlapped(self) -> int:
        st = self.state
        worst, who = -1.0, 0
        pairs = self.neighbors.pairs()
        if pairs.shape[0]:
            d = st.x[pairs[:, 1]] - st.x[pairs[:, 0]]
            L = self.domain.length
            per = self.domain.periodic_array
            d[:, per] -= L[per] * np.floor(d[:, per] / L[per] + 0.5)
            ov = (st.radius[pairs[:, 0]] + st.radius[pairs[:, 1]] - np.sqrt((d * d).sum(1)))
            ov /= 2 * np.minimum(st.radius[pairs[:, 0]], st.radius[pairs[:, 1]])
            k = int(np.argmax(ov))
            worst, who = float(ov[k]), int(pairs[k, 0])
        for w in self.walls:
            ov = w.overlap(st.x, st.radius) / (2 * st.radius)
            k = int(np.argmax(ov))
            if ov[k] > worst:
                worst, who = float(ov[k]), k
        return who

    def diagnostics(self) -> dict[str, float]:
        """Kinetic and rotational energy [J], gravitational potential energy [J] (relative to the
        origin), elastic energy in the springs [J] (from the last force evaluation), granular
        temperature T = <|c|^2>/3 [m^2/s^2], momentum [kg m/s], contact count, max overlap /
        diameter, dt [s], neighbour-list rebuilds and particle count."""
        st = self.state
        stats = self._last_stats if self._last_stats is not None else np.zeros((1, N_STATS))
        n = st.n
        v = st.v
        ke = 0.5 * float(np.sum(st.mass * np.sum(v * v, axis=1)))
        rot = 0.5 * float(np.sum(st.inertia * np.sum(st.omega ** 2, axis=1)))
        pe_g = -float(np.sum(st.mass * (st.x @ self.gravity)))
        if n:
            c = v - v.mean(axis=0)
            temp = float(np.mean(np.sum(c * c, axis=1)) / 3.0)
        else:
            temp = 0.0
        p = (st.mass[:, None] * v).sum(axis=0) if n else np.zeros(3)
        out = {
            "time": self.time, "step": self.step_count, "dt": self._last_dt if self._last_dt is not None else math.nan,
            "kinetic_energy": ke, "rotational_energy": rot, "gravity_energy": pe_g,
            "elastic_energy": float(stats[:, STAT_ENERGY].sum()),
            "granular_temperature": temp,
            "momentum_x": float(p[0]), "momentum_y": float(p[1]), "momentum_z": float(p[2]),
            "contacts": int(stats[:, STAT_CONTACTS].sum()),
            "wall_contacts": int(stats[:, STAT_WALL_CONTACTS].sum()),
            "max_overlap_ratio": float(stats[:, STAT_MAX_OVERLAP].max()),
            "neighbor_rebuilds": self.neighbors.rebuilds, "particles": n,
            "force_evaluations": self.force_evaluations,
        }
        out["added_count"] = self.added_count
        out["removed_count"] = self.removed_count
        out["removed_mass"] = self.removed_mass
        for obj in self.components.values():
            if hasattr(obj, "diagnostics"):
                out.update(obj.diagnostics())
        if self.integrator is not None:
            out.update(self.integrator.diagnostics())
        return out
