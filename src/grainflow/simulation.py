"""The run loop: a soft-sphere DEM simulation scripted from Python.

Run-loop contract (DESIGN.md practice 8). One call of :meth:`Simulation.step` does, in order:

1. ``pre_force`` hooks (insertion, prescribed motion, reordering);
2. wall motion for the step (a wall's velocity applies from its ``motion_start`` on);
3. neighbour check: if the list is invalid or the last step's scan found a particle that moved
   more than skin/2, check the state, wrap periodic positions and rebuild the list (springs
   carried over by persistent id);
4. ``integrator.advance(system, backend, terms, dt_limit)``: one accepted step of the scheme
   (symplectic Euler by default, or the adaptive embedded pair), every force term evaluated by
   the backend inside its fused passes; the scheme never commits;
5. commit, by the Simulation alone: the step's positions, velocities, spins and loads are
   swapped into the state, the springs made current, moving walls advanced, time and step
   counters increased, the system's version bumped;
6. the unphysical-state check (NaN, overlap > 50 % of a diameter, particle outside the domain),
   which raises :class:`SimulationError`;
7. ``post_step`` hooks (monitors, output, checkpoints, progress), each on its own trigger.

:meth:`Simulation.advance_to` (land exactly on a time) is the one run-to-time loop, used by
:meth:`Simulation.run`, the command line and (later) the fluid coupling's sub-stepping. Where
nothing needs Python between steps (no rebuild, check, hook or landing due; see
:meth:`Simulation._steps_in_one_call`), it takes a run of fixed Euler steps in one backend call,
with the results of as many :meth:`Simulation.step` calls, bitwise; stages 1-3 and 5-7 then
happen once for the run.

dt is an explicit input of each step (DESIGN.md practice 5); by default it is the shortest
collision time of all particle-particle and particle-wall pairs divided by ``tcoll_ratio``
(MFiX's DTSOLID rule, default 50).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .backends import make_backend
from .backends.cpu import MeshSlotOverflow
from .errors import SimulationError
from .forces import terms_for
from .forces.mesh import MeshPosition
from .forces.walls import (advance_walls, next_motion_start, runs_can_move, sync_wall_motion,
                           wall_points_from_rows)
from .geometry.domain import Domain
from .geometry.mesh import MeshWall
from .geometry.walls import WALL_ROW, PlaneWall, RevolvedWall, mark_joined_rims
from .integrators.euler import EulerIntegrator
from .kernels.mesh_body import MESH_SLOTS
from .landing import landing_tolerance
from .materials import ContactModel, Material
from .physics.pair_parameters import MODEL_LSD
from .state import ParticleState, core_schema
from .system import System

MAX_OVERLAP_RATIO = 0.5
"""Overlap / diameter above which a state is unphysical (the run stops with an error)."""

STEPS_PER_CALL = 1024
"""Default :attr:`Simulation.steps_per_call`: the most steps run in one backend call."""

MAX_SECONDS_PER_CALL = 0.05
"""Wall time [s] one call of several steps should not exceed (estimated from the last step
times), so that Ctrl-C, deadlines and the worker chooser act promptly."""

WATCH_MARGIN = 1e-9
"""Margin of the watch planes' test in the compiled scan, relative to the largest coordinate
of the domain and the planes: the kernel's dot product and the hook's NumPy one may round
differently, so a centre within the margin of a plane also ends a run of steps (one call
more, never a step the hook misses)."""


try:
    from _signal import signal as _raw_signal
    """CPython's signal.signal without the wrapper that turns handlers into enum members:
    0.8 instead of 22 us per call, paid twice per run of steps in one call."""
except ImportError:                                      # another interpreter
    _raw_signal = signal.signal


@contextlib.contextmanager
def _interrupts_held():
    """Hold SIGINT (Ctrl-C) back for the block: a signal that arrives is recorded and raised
    again, under the handler that was installed, when the block ends (main thread only, where
    Python runs signal handlers). Around a run of steps in one call and its commit: the
    compiled loop writes the state's arrays in place, so a KeyboardInterrupt between it and
    the commit would leave positions and time out of step. Single steps are not held."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = _raw_signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        _raw_signal(signal.SIGINT, previous)
        if caught:
            signal.raise_signal(signal.SIGINT)


@dataclass
class Hook:
    """A callable ``fn(sim)`` run at ``stage`` ("pre_force" or "post_step") every ``every_steps``
    steps or every ``every_time`` seconds of simulated time (whichever is given).
    ``only_at_rebuilds``: an every-step hook that does nothing unless the neighbour list is
    rebuilt in (or, before the force pass, due for) that step, such as a reordering policy;
    it does not stop :meth:`Simulation.run` from taking the steps between rebuilds in one
    backend call. ``watch_planes`` ((k, 6): unit normal, point [m] per row): an every-step
    post-step hook that does nothing unless some particle centre is past one of these planes
    ((x - point) . normal > 0) after the step, such as a plane outlet; a run of steps in one
    backend call stops after any step that brings a centre to such a plane (within a
    round-off margin, :data:`WATCH_MARGIN`), so the hook acts after exactly the steps it would
    act after one step at a time."""

    fn: Callable[["Simulation"], None]
    stage: str = "post_step"
    every_steps: int | None = None
    every_time: float | None = None
    next_time: float = field(default=0.0)
    only_at_rebuilds: bool = False
    watch_planes: np.ndarray | None = None

    def stop_time(self) -> float:
        """Earliest time [s] at which :meth:`due` would be true again (inf for step hooks)."""
        if self.every_time is None:
            return math.inf
        return self.next_time - landing_tolerance(self.next_time)

    def due(self, sim: "Simulation") -> bool:
        if self.every_steps is not None:
            return sim.step_count % self.every_steps == 0
        if self.every_time is not None:
            if sim.time >= self.stop_time():
                while self.next_time <= sim.time + landing_tolerance(sim.time):
                    self.next_time += self.every_time
                return True
            return False
        return True


class Simulation:
    """A DEM simulation of spheres in a box with walls.

    Parameters: ``domain`` (:class:`Domain`), ``materials`` (particle materials, their order
    gives the type index), ``contacts`` (:class:`ContactModel`), ``gravity`` [m/s^2], ``walls``
    (plane walls, surfaces of revolution, meshes), ``skin`` [m] (default 0.1 x the largest
    diameter), ``dt`` [s] (fixed step; default: min collision time / ``tcoll_ratio``),
    ``threads`` (Numba threads; default all), ``impact_speed`` [m/s] (Hertz only: the speed at
    which the collision time is evaluated; default twice the largest particle speed, at least
    1 m/s), ``seed`` (of :attr:`rng`), ``integrator`` (default
    :class:`~grainflow.integrators.euler.EulerIntegrator`), ``backend`` ("cpu"),
    ``adapt_workers`` (default True: the backend runs its ``threads`` chunks with the number
    of worker threads it measures fastest, which matters on a loaded machine; results are the
    same either way), ``ordering`` (spatial reordering of particle memory: a method name of
    :data:`grainflow.ordering.ORDERINGS` or "auto", reordering every 10 neighbour rebuilds, or
    a :class:`~grainflow.ordering.ReorderPolicy`; default "cell", the fastest measured
    (docs/reordering.md); None or "none": off).

    Roles: :attr:`system` holds the data, :attr:`backend` launches the kernels,
    :attr:`terms` are the force terms, :attr:`integrator` computes steps; this object runs
    the loop, the hooks and the commits.
    """

    def __init__(self, domain: Domain, materials: list[Material], contacts: ContactModel,
                 gravity=(0.0, 0.0, 0.0), walls: list[PlaneWall] = (), skin: float | None = None,
                 dt: float | None = None, tcoll_ratio: float = 50.0, threads: int | None = None,
                 impact_speed: float | None = None, seed: int = 0, integrator=None,
                 backend: str = "cpu", adapt_workers: bool = True, ordering="cell",
                 fluid=None):
        if not materials:
            raise ValueError("materials: at least one particle material is needed")
        names = [m.name for m in materials]
        if len(set(names)) != len(names):
            raise ValueError(f"materials: names must be unique, got {names}")
        if dt is not None and not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be > 0 s, got {dt}")
        if not tcoll_ratio > 0:
            raise ValueError(f"tcoll_ratio: must be > 0, got {tcoll_ratio}")
        if skin is not None and not (math.isfinite(skin) and skin > 0):
            raise ValueError(f"skin: must be > 0 m, got {skin}")
        for k, w in enumerate(walls):
            if not isinstance(w, (PlaneWall, RevolvedWall, MeshWall)):
                raise TypeError(f"walls[{k}]: expected PlaneWall, RevolvedWall or MeshWall, got "
                                f"{type(w).__name__}")
        analytic = [w for w in walls if not isinstance(w, MeshWall)]
        meshes = [w for w in walls if isinstance(w, MeshWall)]
        mark_joined_rims(analytic)
        self.backend = make_backend(backend, threads, adapt_workers=adapt_workers)
        wall_rows = np.array([w.row(contacts.wall_material_index(w.material))
                              for w in analytic]).reshape(len(analytic), WALL_ROW)
        self.system = System(domain, list(materials), contacts, gravity, analytic, meshes,
                             wall_rows, None, self.backend.neighbor_list(skin or 1.0))
        self.terms = terms_for(self.system, fluid=fluid is not None)
        """The force terms (gravity, analytic walls, meshes, the fluid force), evaluated by
        the backend."""
        schema = core_schema()
        for term in self.terms:
            for spec in term.fields:
                schema.register(spec)
        self.system.state = ParticleState(
            schema, 0, dims={"n_walls": len(analytic), "n_mesh_slots": MESH_SLOTS * len(meshes)})
        self.fluid = fluid
        """The gas of a CFD-DEM run (:class:`~grainflow.fluid.coupling.FluidCoupling`) or
        None: :meth:`advance_to` then takes fluid steps, each sub-stepping the particles."""
        if fluid is not None:
            fluid.attach(self, next(t for t in self.terms if t.name == "fluid"))
        self.components: dict = {}
        """Named run-time components with state (sources, outlets, moving meshes): objects
        with ``state_dict()`` -> JSON-able dict and ``load_state_dict(d)``, checkpointed."""
        for k, m in enumerate(meshes):
            self.components[f"mesh:{m.name or k}"] = MeshPosition(m)
        self.user_skin = skin
        self.fixed_dt = dt
        self.tcoll_ratio = float(tcoll_ratio)
        self.impact_speed = impact_speed
        self.rng = np.random.default_rng(seed)
        """Random generator for run-time randomness (sources); its state is checkpointed."""
        self.time = 0.0
        self.step_count = 0
        self.force_evaluations = 0
        self.hooks: list[Hook] = []
        self._dt_cache: float | None = None
        self._tc_cache: float | None = None
        self._last_dt: float | None = None
        self._last_stats: np.ndarray | None = None
        self._list_still_valid = False
        self._seconds_per_step = 0.0
        self._watch_key = None
        self._in_fluid_step = False
        self.steps_per_call = STEPS_PER_CALL
        """The most steps :meth:`run` and :meth:`advance_to` take in one backend call where
        nothing needs Python between them (same results; 1: one call per step)."""
        self.added_count = 0
        self.added_mass = 0.0
        self.removed_count = 0
        self.removed_mass = 0.0
        """Particles (and their mass [kg]) ever added and removed: the mass balance is
        ``state.n == added_count - removed_count``."""
        self._expected_radii: dict[int, list[float]] = {}
        self.backend.resize(self.system)
        self._integrator = None
        self.integrator = integrator
        self.reorderer = None
        """The spatial-reordering hook installed by :func:`grainflow.ordering.install`, if any."""
        if ordering is not None and ordering != "none":
            from .ordering import ReorderPolicy, install
            policy = ordering if isinstance(ordering, ReorderPolicy) else \
                ReorderPolicy(ordering, every_rebuilds=10)
            self.reorderer = install(self, policy)

    # -- the roles' data, for scripts -----------------------------------------------------------
    state = property(lambda self: self.system.state, doc="The particle state (SoA arrays).")
    neighbors = property(lambda self: self.system.neighbors, doc="The neighbour list.")
    domain = property(lambda self: self.system.domain)
    materials = property(lambda self: self.system.materials)
    contacts = property(lambda self: self.system.contacts)
    gravity = property(lambda self: self.system.gravity, doc="Gravity [m/s^2].")
    walls = property(lambda self: self.system.walls,
                     doc="The analytic walls (planes, surfaces of revolution), in row order.")
    meshes = property(lambda self: self.system.meshes, doc="The triangle-mesh walls.")
    wall_rows = property(lambda self: self.system.wall_rows)
    pp_table = property(lambda self: self.system.pp_table)
    pw_table = property(lambda self: self.system.pw_table)
    threads = property(lambda self: self.backend.threads, doc="Worker threads of the backend.")

    @property
    def integrator(self):
        """The time-stepping scheme (an object of the protocol in
        :mod:`grainflow.integrators.base`); setting None installs symplectic Euler."""
        return self._integrator

    @integrator.setter
    def integrator(self, value) -> None:
        value = EulerIntegrator() if value is None else value
        value.attach(self.system)
        self._integrator = value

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
        self.backend.resize(self.system)
        self.neighbors.invalidate()
        self.system.touch()
        self._dt_cache = None
        self._tc_cache = None
        return ids

    def expect_particles(self, radius: float, material: str | None = None) -> None:
        """Declare that particles of ``radius`` [m] and ``material`` will be inserted later
        (by a source), so the default dt accounts for them before they exist."""
        t = self.material_index(material) if material is not None else 0
        self._expected_radii.setdefault(t, []).append(float(radius))
        self._dt_cache = None
        self._tc_cache = None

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
        self.backend.remove(self.system, ~mask_remove)
        self.backend.resize(self.system)
        self.system.touch()
        return count

    def permute(self, perm: np.ndarray) -> None:
        """Reorder particle memory (new index k holds old index perm[k]); physics unchanged.
        A valid neighbour list is renumbered with the particles (no rebuild)."""
        self.backend.permute(self.system, perm)
        self.system.touch()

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
            if nt == 1:                 # (one type: every particle, without the selection)
                if st.n:
                    min_mass[t] = st.mass.min()
                    min_radius[t] = st.radius.min()
            else:
                sel = st.type == t
                if np.any(sel):
                    min_mass[t] = st.mass[sel].min()
                    min_radius[t] = st.radius[sel].min()
            for rt in self._expected_radii.get(t, ()):      # particles sources will insert
                mt = self.materials[t].density * 4.0 / 3.0 * np.pi * rt ** 3
                if min_mass[t] == 0 or mt < min_mass[t]:
                    min_mass[t], min_radius[t] = mt, rt
        speed = self.impact_speed
        if speed is None and self.contacts.model != MODEL_LSD:
            # (the impact speed sets the Hertz collision time only; LSD's does not depend
            # on it)
            vmax = float(np.sqrt((st.v ** 2).sum(1)).max()) if st.n else 0.0
            speed = max(2.0 * vmax, 1.0)
        return self.contacts.collision_times(self.materials, min_mass, min_radius,
                                             1.0 if speed is None else speed,
                                             with_walls=bool(self.walls or self.meshes),
                                             tables=(self.system.pp_table,
                                                     self.system.pw_table))

    @property
    def collision_time(self) -> float:
        """Shortest collision time t_c [s] of the pairs present (cached until particles are
        added or expected)."""
        if self._tc_cache is None:
            times = self.collision_times()
            if not times:
                raise ValueError("dt: no particles yet, so no collision time to derive dt from")
            self._tc_cache = float(min(times.values()))
        return self._tc_cache

    @property
    def dt(self) -> float:
        """Default step [s]: the fixed dt if given, else min collision time / tcoll_ratio."""
        if self.fixed_dt is not None:
            return self.fixed_dt
        if self._dt_cache is None:
            self._dt_cache = self.collision_time / self.tcoll_ratio
        return self._dt_cache

    def add_hook(self, fn, stage: str = "post_step", every_steps: int | None = None,
                 every_time: float | None = None, only_at_rebuilds: bool = False,
                 watch_planes=None) -> Hook:
        """Run ``fn(sim)`` at ``stage`` ("pre_force" | "post_step") every ``every_steps`` steps
        or every ``every_time`` [s] of simulated time (neither: every step;
        ``only_at_rebuilds``, ``watch_planes``: see :class:`Hook`)."""
        if stage not in ("pre_force", "post_step"):
            raise ValueError(f"hook stage must be 'pre_force' or 'post_step', got {stage!r}")
        if watch_planes is not None:
            watch_planes = np.array(watch_planes, dtype=np.float64).reshape(-1, 6)
            norms = np.linalg.norm(watch_planes[:, :3], axis=1)
            if stage != "post_step" or every_steps is not None or every_time is not None:
                raise ValueError("watch_planes: only for a post-step hook run every step")
            if not (np.all(np.isfinite(watch_planes)) and np.all(np.abs(norms - 1.0) < 1e-9)):
                raise ValueError(f"watch_planes: expected rows (unit normal, point) of finite "
                                 f"numbers, got {watch_planes.tolist()}")
        next_time = self.time
        if every_time is not None and self.time > 0:
            # keep the t = k * every_time grid of an uninterrupted run (restarts)
            tol = landing_tolerance(self.time)
            next_time = every_time * (math.floor((self.time + tol) / every_time) + 1)
        hook = Hook(fn, stage, every_steps, every_time, next_time=next_time,
                    only_at_rebuilds=bool(only_at_rebuilds), watch_planes=watch_planes)
        self.hooks.append(hook)
        return hook

    def _run_hooks(self, stage: str, timed: bool | None = None) -> None:
        """Run the due hooks of ``stage``; ``timed`` True / False: only those with / without
        a time trigger. Inside a fluid step the timed ones wait for its end
        (:meth:`advance_to`)."""
        if self._in_fluid_step:
            timed = False
        for h in self.hooks:
            if timed is not None and (h.every_time is not None) != timed:
                continue
            if h.stage == stage and h.due(self):
                h.fn(self)

    def _hook_stop_time(self) -> float:
        """Earliest time a hook the particle steps must stop for is due [s]."""
        return min((h.stop_time() for h in self.hooks
                    if not (self._in_fluid_step and h.every_time is not None)),
                   default=math.inf)

    @property
    def rebuild_due(self) -> bool:
        """True when the coming step rebuilds the neighbour list (list invalid, or the last
        step's scan found a displacement above skin/2); reordering hooks permute then."""
        return (not self.neighbors.valid) or (not self._list_still_valid)

    def ensure_neighbors(self, known_valid: bool = False) -> None:
        """Rebuild the neighbour list if it is invalid or the skin criterion is violated
        (``known_valid``: the caller has just checked the displacements)."""
        st = self.state
        nl = self.neighbors
        if known_valid and nl.valid and st.n == nl.x_ref.shape[0]:
            return
        if self.backend.needs_rebuild(self.system):
            self.check_state()
            self.backend.rebuild(self.system, skin=self.skin)
        # valid at the committed state now: the coming steps may run in one call (else the
        # first step after every rebuild took a call of its own)
        self._list_still_valid = bool(nl.valid)

    def compute_forces(self, dt: float = 0.0) -> dict:
        """Evaluate every force term at the committed state into ``state.force`` /
        ``state.torque`` [N, N m] (springs advanced by v_t dt into scratch; nothing committed
        changes). Returns the contact statistics (:meth:`CpuBackend.summarize`)."""
        self.ensure_neighbors()
        stats = self.backend.forces(self.system, self.terms, dt)
        self.force_evaluations += 1
        return self.backend.summarize(stats)

    def _prepare_step(self) -> None:
        """Stages 1-3 of the contract: pre-force hooks, wall motion, neighbour check."""
        self._run_hooks("pre_force")
        self.backend.begin_step()
        sync_wall_motion(self.system, self.time)
        try:
            self.system.t_collision = self.collision_time
        except ValueError:          # no particles yet (a source inserts them later)
            if self.fixed_dt is None:
                raise ValueError("step: no particles (and none expected), so no collision "
                                 "time to derive dt from: add particles or give dt") from None
            self.system.t_collision = None
        self.system.dt_default = self.dt
        self.system.step_horizon = self._step_horizon()
        self.ensure_neighbors(known_valid=self._list_still_valid)

    def _step_horizon(self) -> float:
        """How far [s] the coming step may end ahead of the current time before a hook must
        act or a wall's motion starts (``system.step_horizon``): 0 when a hook must see
        every step (no trigger known in advance), else the time to the earliest of the two
        (inf if none)."""
        for h in self.hooks:
            if (h.every_steps is None and h.every_time is None and not h.only_at_rebuilds
                    and h.watch_planes is None):
                return 0.0
        stop = min(self._hook_stop_time(), next_motion_start(self.walls, self.time))
        return max(stop - self.time, 0.0)

    def step(self, dt: float | None = None, dt_limit: float | None = None,
             land_on: float | None = None) -> float:
        """Advance by one accepted step of :attr:`integrator`; returns its dt [s] (with a
        :attr:`fluid`, a particle step with the fluid force of the last fluid step frozen:
        the gas advances in :meth:`advance_to` only). ``dt`` [s]:
        this step's size (fixed-step schemes only; default the scheme's); ``dt_limit`` [s]: a
        cap on it; ``land_on`` [s]: when the step taken is exactly ``dt_limit``, the time
        becomes ``land_on`` (:meth:`advance_to` lands on a time so, free of round-off)."""
        started = time.perf_counter()
        self._prepare_step()
        result = self._advance(dt_limit=dt_limit, dt=dt)
        landed = land_on is not None and dt_limit is not None and result.dt == dt_limit
        self._commit(result, land_on=land_on if landed else None, started=started)
        return result.dt

    def _advance(self, **kwargs):
        try:
            return self.integrator.advance(self.system, self.backend, self.terms, **kwargs)
        except MeshSlotOverflow as exc:
            raise SimulationError(
                f"{exc.args[0]} mesh contacts beyond the {MESH_SLOTS} slots per particle and "
                f"mesh at t = {self.time:.6g} s (step {self.step_count}): a particle touches "
                f"more than {MESH_SLOTS} mesh features at once (a mesh much finer than the "
                f"particles, or a deep overlap). Coarsen the mesh or reduce dt.") from None

    def _full_steps(self, max_steps: int, dt: float | None = None, t_end: float = math.inf,
                    eps_end: float = 0.0) -> int:
        """Take at least one and at most ``max_steps`` full steps of the scheme (size ``dt``
        [s] or its own), none of them ending within one step of ``t_end`` [s] except the
        first (the caller checked it); returns the steps taken. Where nothing needs Python
        between steps (:meth:`_steps_in_one_call`), they run in one backend call, with the
        results of as many :meth:`step` calls, bitwise."""
        started = time.perf_counter()
        self._prepare_step()
        # no step longer than the fixed one may pass the landing time
        self.system.step_horizon = min(self.system.step_horizon, t_end - eps_end - self.time)
        t_stop = min(self._hook_stop_time(), next_motion_start(self.walls, self.time))
        k_max = self._steps_in_one_call(max_steps, t_stop)
        if k_max <= 1:
            self._commit(self._advance(dt=dt), land_on=None, started=started)
            return 1
        skin = self.neighbors.skin
        self._update_watch_planes()
        with _interrupts_held():
            # the loop writes the state's arrays in place: a Ctrl-C must not land between it
            # and the commit (it is delivered right after, on a committed state)
            result = self.integrator.advance_steps(
                self.system, self.backend, self.terms, k_max, self.time,
                t_stop=t_stop, t_end=t_end, eps_end=eps_end, disp2_limit=(0.5 * skin) ** 2,
                overlap_limit=MAX_OVERLAP_RATIO, dt=dt)
            self._commit(result, land_on=None, started=started, run_hooks=False)
        self._run_hooks("post_step")
        return result.steps

    def _update_watch_planes(self) -> None:
        """The hooks' watch planes as the post-step scan reads them (``system.watch_planes``:
        normal, point, margin; the margin is :data:`WATCH_MARGIN` times the domain's size)."""
        planes = [h.watch_planes for h in self.hooks if h.watch_planes is not None]
        key = tuple(id(p) for p in planes)
        if key == self._watch_key:
            return
        rows = np.zeros((sum(p.shape[0] for p in planes), 7))
        if planes:
            rows[:, :6] = np.concatenate(planes)
            size = float(np.max(np.abs(np.concatenate(
                [self.domain.lo_array, self.domain.hi_array, rows[:, 3:6].ravel()]))))
            rows[:, 6] = WATCH_MARGIN * size
        self.system.watch_planes = rows
        self._watch_key = key

    def _steps_in_one_call(self, max_steps: int, t_stop: float) -> int:
        """How many of the coming steps may run in one backend call (1: take one step the
        usual way). They may when the scheme offers ``advance_steps`` (fixed-step Euler),
        :attr:`steps_per_call` allows it, the list is valid, no mesh, no wall that can move
        other than a plane wall (which the loop moves, where the scheme's runs move walls:
        ``runs_move_walls``; runs stop at a wall's motion start), and every
        hook has a trigger known in advance (steps, time) or acts only at rebuilds; the count
        stops at the next step-count trigger, the worker chooser's next decision and about
        ``MAX_SECONDS_PER_CALL`` of wall time (so Ctrl-C and deadlines stay prompt);
        none when a hook is due now (``t_stop`` [s]: the earliest :meth:`Hook.stop_time`)."""
        if max_steps <= 1 or self.steps_per_call <= 1:
            return 1
        if not hasattr(self.integrator, "advance_steps") or self.system.meshes:
            return 1
        st = self.state
        nl = self.neighbors
        if not (st.n and nl.valid and self._list_still_valid and nl.x_ref.shape[0] == st.n):
            return 1
        if (any(any(w.velocity) for w in self.walls)
                and not (getattr(self.integrator, "runs_move_walls", False)
                         and runs_can_move(self.walls))):
            return 1
        k = min(int(max_steps), int(self.steps_per_call))
        for h in self.hooks:
            if h.every_steps is not None:
                k = min(k, h.every_steps - self.step_count % h.every_steps)
            elif (h.every_time is None and not h.only_at_rebuilds
                  and h.watch_planes is None):
                return 1
        if self.time >= t_stop:
            return 1
        k = min(k, self.backend.steps_to_decision())
        if self._seconds_per_step > 0:
            k = min(k, max(1, int(MAX_SECONDS_PER_CALL / self._seconds_per_step)))
        return k

    def _commit(self, result, land_on: float | None, started: float | None = None,
                run_hooks: bool = True) -> None:
        """Stages 5-7: make the step current, check it, run the post-step hooks. A result
        of several steps (``result.steps``, from ``advance_steps``) was written in place
        (``result.in_place``): the state already holds it."""
        st = self.state
        arr = st.arrays
        k = result.steps
        swap = not result.in_place
        if swap:
            released_kin = (arr["x"], arr["v"], arr["omega"])
            arr["x"], arr["v"], arr["omega"] = result.kinematics
            released_loads = None
            if result.loads is not None:
                released_loads = (arr["force"], arr["torque"])
                arr["force"], arr["torque"] = result.loads
            self.backend.commit_springs(self.system)
        if self.system.walls_moving:            # set by sync_wall_motion
            if result.walls_moved:              # a run of steps moved the rows itself
                wall_points_from_rows(self.system)
            else:
                advance_walls(self.system, result.dt)
        if land_on is not None:
            self.time = land_on
        else:
            # a run of steps in one call gives its end time (one step of it may be a
            # free flight of several dt); a single step its dt
            self.time = (result.end_time if math.isfinite(result.end_time)
                         else self.time + result.dt)
        self.step_count += k
        self.force_evaluations += result.force_evaluations
        self.system.touch()
        if swap:
            if self.fluid is not None:
                self.fluid.book_step(self, result, released_kin)
            self.integrator.committed(self.system, result, released_kin, released_loads)
        self._last_stats = result.stats.copy()
        self._last_dt = result.dt
        self._list_still_valid = bool(result.max_displacement2 <= (0.5 * self.neighbors.skin) ** 2)
        if (result.found_bad or result.found_outside
                or self.backend.max_overlap(result.stats) > MAX_OVERLAP_RATIO):
            self.check_state(result.stats)
        if started is not None:
            seconds = (time.perf_counter() - started) / k
            if result.force_evaluations:
                # (a call of free-flight steps alone says nothing of a step's cost: its
                # time is the Python around one flight, and would cap the next call's steps)
                self._seconds_per_step = seconds
            self.backend.record_steps(seconds, k)
        if run_hooks:
            self._run_hooks("post_step")

    def advance_to(self, t_end: float, should_stop: Callable[[], bool] | None = None) -> bool:
        """Advance until ``time`` == ``t_end`` [s] exactly: the scheme's own steps, the last
        one (or two, for an adaptive scheme) cut to land on ``t_end``; with a :attr:`fluid`,
        fluid steps, each sub-stepping the particles (:meth:`advance_particles_to`).
        ``should_stop()``, if given, is asked after every step (or run of steps taken in one
        call: see :meth:`_full_steps`; with a fluid, after every fluid step); True ends the
        call early. Returns whether ``t_end`` was reached."""
        if not math.isfinite(t_end):
            raise ValueError(f"advance_to: t_end must be finite, got {t_end}")
        if self.fluid is None:
            return self.advance_particles_to(t_end, should_stop)
        eps = landing_tolerance(t_end)
        while self.time < t_end - eps:
            self._run_hooks("pre_force", timed=True)
            with _interrupts_held():
                # a fluid step is not split by Ctrl-C: the gas and the particles stay at one
                # time for checkpoints
                self._in_fluid_step = True
                try:
                    self.fluid.step(self, t_end)
                finally:
                    self._in_fluid_step = False
            self._run_hooks("post_step", timed=True)
            if should_stop is not None and should_stop():
                return self.time >= t_end - eps
        return True

    def advance_particles_to(self, t_end: float,
                             should_stop: Callable[[], bool] | None = None) -> bool:
        """The particles alone to ``t_end`` [s] (:meth:`advance_to` without a fluid; with
        one, its sub-stepping through a fluid step, the fluid force frozen; hooks on a time
        trigger then run at the first fluid-step boundary at or after their time, so output
        and checkpoints see the gas and the particles at one time, and the fluid steps, which
        output does not cut, do not depend on the output settings)."""
        if not math.isfinite(t_end):
            raise ValueError(f"advance_to: t_end must be finite, got {t_end}")
        eps = landing_tolerance(t_end)
        while self.time < t_end - eps:
            remaining = t_end - self.time
            if self.fixed_dt is not None or self.state.n or self._expected_radii:
                self.system.dt_default = self.dt
            limit = self.integrator.landing_limit(remaining, self.system)
            if limit is None:
                self._full_steps(1 << 30, t_end=t_end, eps_end=eps)
            else:
                self.step(dt_limit=limit, land_on=t_end if limit == remaining else None)
            if should_stop is not None and should_stop():
                return self.time >= t_end - eps
        return True

    def run(self, time: float | None = None, steps: int | None = None,
            dt: float | None = None) -> None:
        """Advance for a simulated ``time`` [s] (landing on it exactly) or ``steps`` steps
        (``dt`` [s]: their size, fixed-step schemes only)."""
        if (time is None) == (steps is None):
            raise ValueError("run: give exactly one of time=... [s] or steps=...")
        if steps is not None:
            if self.fluid is not None:
                raise ValueError("run: with a fluid, give time=... [s] (a fluid step spans "
                                 "many particle steps)")
            done = 0
            while done < int(steps):
                done += self._full_steps(int(steps) - done, dt=dt)
            return
        if not time >= 0:
            raise ValueError(f"run: time must be >= 0 s, got {time}")
        if dt is not None:
            raise ValueError("run: dt is given per step; with time=..., set the scheme's dt "
                             "(EulerIntegrator(dt=...)) or the Simulation's dt")
        self.advance_to(self.time + float(time))

    # -- checks and diagnostics ------------------------------------------------------------------
    def check_state(self, stats: np.ndarray | None = None) -> None:
        """Raise :class:`SimulationError` on NaN, excessive overlap or a particle outside the
        non-periodic extent of the domain, naming the particle, the time and the likely cause."""
        st = self.state
        if st.n == 0:
            return
        found = self.backend.scan_state(self.system)
        worst = self.backend.max_overlap(stats) if stats is not None else 0.0
        if np.all(found < 0) and worst <= MAX_OVERLAP_RATIO:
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
        if worst > MAX_OVERLAP_RATIO:
            ratio = worst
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
        contacts = self.backend.summarize(self._last_stats)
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
            "elastic_energy": contacts["elastic_energy"],
            "granular_temperature": temp,
            "momentum_x": float(p[0]), "momentum_y": float(p[1]), "momentum_z": float(p[2]),
            "contacts": contacts["contacts"],
            "wall_contacts": contacts["wall_contacts"],
            "max_overlap_ratio": contacts["max_overlap_ratio"],
            "neighbor_rebuilds": self.neighbors.rebuilds, "particles": n,
            "force_evaluations": self.force_evaluations,
        }
        out["added_count"] = self.added_count
        out["removed_count"] = self.removed_count
        out["removed_mass"] = self.removed_mass
        for obj in self.components.values():
            if hasattr(obj, "diagnostics"):
                out.update(obj.diagnostics())
        if self.fluid is not None:
            out.update(self.fluid.diagnostics())
        out.update(self.integrator.diagnostics())
        return out

    def engine_nbytes(self) -> int:
        """Bytes held by the engine: particle state, neighbour list, backend scratch and the
        integrator's trial buffers."""
        total = self.state.nbytes() + self.neighbors.nbytes() + self.backend.nbytes()
        for value in vars(self.integrator).values():
            arrays = value if isinstance(value, tuple) else (value,)
            total += sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))
        return total

    # -- checkpoint ------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything the next step reads, as nested dicts of JSON-able values and NumPy
        arrays (what :mod:`grainflow.io.checkpoint` serialises): the run's scalars, the
        particles, the neighbour list, the walls, the run-time components, the last
        statistics and the integrator's state."""
        d = {
            "run": {"time": float(self.time), "step_count": int(self.step_count),
                    "force_evaluations": int(self.force_evaluations),
                    "last_dt": self._last_dt, "dt_cache": self._dt_cache,
                    "tc_cache": self._tc_cache, "fixed_dt": self.fixed_dt,
                    "threads": int(self.threads),
                    "list_still_valid": bool(self._list_still_valid),
                    "rng_state": self.rng.bit_generator.state,
                    "materials": [m.name for m in self.materials],
                    "n_walls": len(self.walls),
                    "domain": {"lo": list(map(float, self.domain.lo)),
                               "hi": list(map(float, self.domain.hi)),
                               "periodic": list(map(bool, self.domain.periodic))},
                    "balance": {"added_count": int(self.added_count),
                                "added_mass": float(self.added_mass),
                                "removed_count": int(self.removed_count),
                                "removed_mass": float(self.removed_mass)}},
            "particles": self.state.state_dict(),
            "neighbors": self.neighbors.state_dict(),
            "walls": {"points": np.array([w.point for w in self.walls],
                                         dtype=np.float64).reshape(-1, 3),
                      "normals": np.array([w.normal for w in self.walls],
                                          dtype=np.float64).reshape(-1, 3),
                      "rows": np.asarray(self.wall_rows, dtype=np.float64).reshape(-1, WALL_ROW)},
            "components": {name: obj.state_dict() for name, obj in self.components.items()},
            "integrator": self.integrator.state_dict(self.system),
        }
        if self._last_stats is not None:
            d["last_stats"] = self._last_stats
        if self.fluid is not None:
            d["fluid"] = self.fluid.state_dict()
        return d

    def check_state_dict(self, d: dict) -> str | None:
        """Why ``d`` cannot be loaded into this simulation (another case's materials, walls or
        domain, missing or inconsistent data, non-finite values); None if it can."""
        for key in ("run", "particles", "neighbors", "walls"):
            if key not in d:
                return f"missing group '/{key}'"
        run = d["run"]
        for key in ("time", "step_count", "force_evaluations", "threads", "rng_state",
                    "materials", "n_walls", "domain"):
            if key not in run:
                return f"missing attribute '{key}'"
        if not math.isfinite(run["time"]) or run["time"] < 0:
            return f"time {run['time']} is not a valid simulated time"
        mine = [m.name for m in self.materials]
        if run["materials"] != mine:
            return (f"it has materials {run['materials']}, the simulation has {mine}: restore "
                    f"into a simulation built from the same case")
        nw = int(run["n_walls"])
        if nw != len(self.walls):
            return f"it has {nw} plane walls, the simulation has {len(self.walls)}"
        dom, dm = run["domain"], self.domain
        if (dom["lo"] != list(map(float, dm.lo)) or dom["hi"] != list(map(float, dm.hi))
                or dom["periodic"] != list(map(bool, dm.periodic))):
            return (f"it has domain {dom}, the simulation has lo={dm.lo}, hi={dm.hi}, "
                    f"periodic={dm.periodic}")
        why = self.state.check_state_dict(d["particles"])
        if why is not None:
            return why
        n = int(d["particles"]["n"])
        why = self.neighbors.check_state_dict(d["neighbors"], n)
        if why is not None:
            return why
        walls = d["walls"]
        for key in ("points", "normals"):
            if key not in walls:
                return f"missing dataset '/walls/{key}'"
        points = np.asarray(walls["points"]).reshape(-1, 3)
        normals = np.asarray(walls["normals"]).reshape(-1, 3)
        if points.shape[0] != nw or normals.shape[0] != nw:
            return f"'/walls' does not hold {nw} walls"
        if not np.all(np.isfinite(points)):
            return "'/walls/points' holds non-finite wall positions"
        for k, w in enumerate(self.walls):
            if not np.allclose(normals[k], w.normal, rtol=0, atol=1e-12):
                return (f"wall {k} ({w.name or 'unnamed'}) has normal {tuple(normals[k])} in "
                        f"the checkpoint, {w.normal} in the simulation")
        comps = d.get("components", {})
        for name in self.components:
            if name not in comps:
                return (f"it has no state for '{name}' (it holds {sorted(comps) or 'none'}): "
                        f"it was written by a case without it")
        if self.fluid is not None:
            if "fluid" not in d:
                return "missing group '/fluid': it was written by a case without a fluid"
            why = self.fluid.check_state_dict(d["fluid"])
            if why is not None:
                return why
        integ = d.get("integrator")
        if integ is not None and integ.get("scheme") == self.integrator.name \
                and hasattr(self.integrator, "check_state_dict"):
            saved = self.state, self.neighbors
            probe = ParticleState(self.state.schema, 0, dims=self.state.dims)
            probe.load_state_dict(d["particles"])
            nl = self.backend.neighbor_list(1.0)
            nl.load_state_dict(d["neighbors"], self.domain.length)
            self.system.state, self.system.neighbors = probe, nl
            try:
                why = self.integrator.check_state_dict(integ, self.system)
            finally:
                self.system.state, self.system.neighbors = saved
            if why is not None:
                return why
        return None

    def load_state_dict(self, d: dict) -> list[str]:
        """Replace the run state by ``d`` (from :meth:`state_dict`), after checking all of it
        (:meth:`check_state_dict`; raises ValueError, changing nothing). Returns warnings:
        another thread count (chunks re-cut: the continuation is physically the same, not
        bitwise), another fixed dt (the checkpoint's is used)."""
        why = self.check_state_dict(d)
        if why is not None:
            raise ValueError(why)
        run = d["run"]
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = run["rng_state"]
            self.rng.bit_generator.state = run["rng_state"]
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"its random generator state does not fit this simulation's "
                             f"generator ({exc})") from None
        notes = []
        self.state.load_state_dict(d["particles"])
        self.backend.resize(self.system)
        self.neighbors.load_state_dict(d["neighbors"], self.domain.length)
        if int(run["threads"]) != self.threads:
            notes.append(f"it was written with {run['threads']} threads, this run uses "
                         f"{self.threads}: the continuation is physically the same but not "
                         f"bitwise identical to the uninterrupted run (set "
                         f"threads={run['threads']} for that)")
        if self.neighbors.chunk_bounds.shape[0] != self.threads + 1 \
                or int(run["threads"]) != self.threads:
            self.backend.rechunk(self.system)
        points = np.asarray(d["walls"]["points"]).reshape(-1, 3)
        for k, w in enumerate(self.walls):
            w.point = tuple(float(p) for p in points[k])
            self.wall_rows[k, 0:3] = points[k]
        self.time = float(run["time"])
        self.step_count = int(run["step_count"])
        sync_wall_motion(self.system, self.time)   # moving walls' velocities and rim flags
        balance = run.get("balance")
        if balance is not None:
            for key, value in balance.items():
                setattr(self, key, value)
        else:
            self.added_count, self.added_mass = self.state.n, float(self.state.mass.sum())
            self.removed_count, self.removed_mass = 0, 0.0
        for name, obj in self.components.items():
            obj.load_state_dict(d["components"][name])
        if self.fluid is not None:
            self.fluid.load_state_dict(d["fluid"])
        self.force_evaluations = int(run["force_evaluations"])
        self._last_dt = run.get("last_dt")
        fixed = run.get("fixed_dt")
        if fixed != self.fixed_dt:
            notes.append(f"it has fixed dt {fixed} s, the simulation {self.fixed_dt} s: the "
                         f"checkpoint's value is used")
        self.fixed_dt = fixed
        self._dt_cache = run.get("dt_cache")
        self._tc_cache = run.get("tc_cache")
        self._list_still_valid = bool(run.get("list_still_valid", False))
        stats = d.get("last_stats")
        self._last_stats = None if stats is None else np.asarray(stats, dtype=np.float64)
        self.system.touch()
        integ = d.get("integrator")
        if integ is not None and integ.get("scheme") == self.integrator.name:
            if self.state.n:
                self.system.t_collision = self.collision_time
                self.system.dt_default = self.dt
            self.integrator.load_state_dict(integ, self.system, self.backend)
        elif hasattr(self.integrator, "reset"):
            self.integrator.reset()
        return notes
