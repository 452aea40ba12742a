"""Two-way CFD-DEM coupling (issue 13; MFiX-DEM and MFIX-Exa's "model A", Garg et al. 2012).

Each fluid step of dt_f [s], in MFIX-Exa's order:

1. deposit, at the particles' positions at t^n, their volume (eps = 1 - eps_s, clipped at
   ``eps_min``), the drag coefficient S_p = sum B_i w / V_c and source S_c = sum B_i v_i w /
   V_c, and the previous step's momentum gap, with B_i = (beta/phi)(eps(x_i), Re_i) V_i from
   the drag law at the interpolated gas fraction and slip (:mod:`grainflow.physics.drag`);
2. advance the gas (:class:`~grainflow.fluid.gas.GasSolver`) by dt_f (its CFL step, cut to
   land on the target time);
3. freeze B_i and C_i = B_i u(x_i) - V_i grad p(x_i) with the new gas velocity and pressure
   gradient (the particle force term :mod:`grainflow.forces.fluid`: F = C_i - B_i v);
4. sub-step the particles to t^(n+1) with :meth:`Simulation.advance_particles_to`, every
   evaluation seeing the fluid force at its own velocity; each particle's impulse is summed
   over the sub-steps, and its gap to what the gas's implicit drag assumed,
   J_i - dt_f (C_i - B_i v_i^n), is returned to the gas in the next step's momentum
   equation, so the total momentum is conserved to round-off (clipping aside).

Deposition and interpolation share their trilinear weights (:mod:`grainflow.fluid.transfer`)
and the optional diffusion filter acts on every deposited field and on the gas velocity and
pressure gradient before interpolation (:mod:`grainflow.fluid.filter`), so the force the gas
feels and the forces the particles feel are exact opposites. The gas fraction at a particle
is interpolated from the already filtered eps.

This module launches its own serial kernels (the transfer and the drag coefficients): a
departure from "only the backend launches kernels" noted in ARCHITECTURE.md.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from ..errors import SimulationError
from ..geometry.walls import PlaneWall
from ..jit import cpu_serial
from ..landing import landing_tolerance
from ..physics.drag import DRAG_LAWS, DRAG_TGS, drag_coefficient
from .boundaries import Boundaries
from .filter import diffusion_filter
from .gas import GasSolver
from .grid import FluidGrid
from .pressure import PressureSolver
from .transfer import deposit, interpolate

MAX_CLIPPED_FRACTION = 0.01
"""Fraction of cells whose gas fraction may be clipped at ``eps_min`` before the run stops."""

TGS_RANGE = {"phi": (0.1, 0.5), "Re": (0.01, 300.0)}
"""Solid fractions and Reynolds numbers the TGS law was fitted for (Tenneti et al. 2011)."""


class DragRangeWarning(UserWarning):
    """A drag law is used outside the range it was fitted for."""


@cpu_serial
def drag_coefficients(law, eps_p, u_p, v, radius, rho, mu, out):
    """B_i = (beta/phi)_i V_i [kg/s] into ``out`` (n,): the law at each particle's gas
    fraction ``eps_p`` (n,) and slip |u_p - v| [m/s] (u_p, v (n, 3))."""
    for i in range(v.shape[0]):
        dx = u_p[i, 0] - v[i, 0]
        dy = u_p[i, 1] - v[i, 1]
        dz = u_p[i, 2] - v[i, 2]
        slip = math.sqrt(dx * dx + dy * dy + dz * dz)
        d = 2.0 * radius[i]
        volume = math.pi * d * d * d / 6.0
        out[i] = drag_coefficient(law, eps_p[i], rho, mu, d, slip) * volume


class FluidCoupling:
    """The gas of a CFD-DEM run and its coupling to the particles (module docstring).

    Parameters (case-file table ``[fluid]``, docs/case-files.md): ``cells`` (3 integers),
    ``density`` [kg/m^3], ``viscosity`` [Pa s], ``drag`` (a name of
    :data:`~grainflow.physics.drag.DRAG_LAWS`), ``boundaries`` (list of face tables,
    :mod:`grainflow.fluid.boundaries`), ``filter_width`` [m] (0: trilinear only),
    ``pressure_solver`` ("amg", "direct", "cg"), ``solver_rtol``, ``cfl``, ``dt_max`` [s],
    ``eps_min``, ``eps_rate_in_constraint``, ``initial_velocity`` (3,) [m/s],
    ``ignore_internal_walls`` (allow particle walls the gas does not see), ``averaging_start``
    [s] (time averages of the gas and the solids from then on, :meth:`means`; None: off)."""

    def __init__(self, cells, density: float = 1.2, viscosity: float = 1.8e-5,
                 drag: str = "gidaspow", boundaries=(), filter_width: float = 0.0,
                 pressure_solver: str = "amg", solver_rtol: float = 1e-8, cfl: float = 0.5,
                 dt_max: float = 1e-3, eps_min: float = 0.2,
                 eps_rate_in_constraint: bool = True, initial_velocity=(0.0, 0.0, 0.0),
                 ignore_internal_walls: bool = False, averaging_start: float | None = None):
        if drag not in DRAG_LAWS:
            raise ValueError(f"fluid.drag: {drag!r}, expected one of {', '.join(DRAG_LAWS)}")
        if not (0.0 < eps_min < 1.0):
            raise ValueError(f"fluid.eps_min: expected 0 < eps_min < 1, got {eps_min!r}")
        if not (math.isfinite(filter_width) and filter_width >= 0):
            raise ValueError(f"fluid.filter_width: expected a length >= 0 m, got "
                             f"{filter_width!r}")
        self.cells = cells
        self.density, self.viscosity = density, viscosity
        self.drag, self.law = drag, DRAG_LAWS[drag]
        self.boundary_tables = list(boundaries)
        self.filter_width = float(filter_width)
        self.eps_min = float(eps_min)
        self.ignore_internal_walls = bool(ignore_internal_walls)
        if averaging_start is not None and not (math.isfinite(averaging_start)
                                                and averaging_start >= 0):
            raise ValueError(f"fluid.averaging.start: expected a time >= 0 s, got "
                             f"{averaging_start!r}")
        self.averaging_start = averaging_start
        self.averages = None
        """Time integrals since ``averaging_start`` (:meth:`means`): 'time' [s], 'eps',
        'velocity', 'pressure', 'solids_mass', 'solids_momentum' (per cell)."""
        self._solver_args = (pressure_solver, solver_rtol)
        self._gas_args = dict(cfl=cfl, dt_max=dt_max, eps_rate=eps_rate_in_constraint,
                              initial_velocity=initial_velocity)
        PressureSolver(pressure_solver, solver_rtol)           # validates the two keys
        self.gas: GasSolver | None = None
        self.grid: FluidGrid | None = None
        self.term = None
        self.steps = 0
        self.clipped_cells = 0
        self._warned_range = False
        self.timings = dict.fromkeys(("deposit", "drag", "gas", "interpolate", "particles"),
                                     0.0)
        """Wall time [s] spent per phase of the fluid steps (benchmarks/cfddem.py): deposit
        (eps, sources, filter), drag (interpolation and coefficients), gas (the gas step;
        its own phases in ``gas.timings``), interpolate (the frozen force), particles."""
        self.sub_steps = 0
        self.booking = False
        """True while the adaptive scheme sub-steps through a fluid step: each accepted step's
        impulse is booked on commit (:meth:`book_step`)."""
        self.s_p = self.s_c = None
        """The last step's deposited drag coefficient S_p [kg/(m^3 s)] and source S_c [N/m^3]."""
        self.last = {"iterations": 0, "continuity_residual": 0.0, "outflow": 0.0}

    # -- set-up ---------------------------------------------------------------------------------
    def attach(self, sim, term) -> None:
        """Build the grid and gas over ``sim``'s domain (its gravity) and check the case
        (module docstring of :mod:`grainflow.fluid.boundaries`; walls the gas cannot see)."""
        self.grid = FluidGrid.over(sim.domain, self.cells)
        bc = Boundaries(self.boundary_tables, self.grid.periodic)
        self.gas = GasSolver(self.grid, bc, self.density, self.viscosity, sim.gravity,
                             PressureSolver(*self._solver_args), **self._gas_args)
        self.term = term
        extent = self.grid.hi - self.grid.lo
        if self.filter_width > 0.5 * float(np.min(extent)):
            raise ValueError(f"fluid.filter_width: {self.filter_width:g} m is wider than half "
                             f"the smallest extent of the domain ({0.5 * np.min(extent):g} m)")
        walls_on_faces = set()
        for k, w in enumerate(sim.walls):
            face = self._face_of(w)
            if face is None and not self.ignore_internal_walls:
                raise ValueError(
                    f"walls[{k}] ({w.name or type(w).__name__}): the gas sees only the "
                    f"domain's faces, not a particle wall inside it; set "
                    f"fluid.ignore_internal_walls = true to run with it anyway")
            walls_on_faces.add(face)
        if sim.meshes and not self.ignore_internal_walls:
            raise ValueError("walls: the gas does not see mesh walls; set "
                             "fluid.ignore_internal_walls = true to run with them anyway")
        for (axis, side), c in bc.faces.items():
            if c.kind == "inflow" and (axis, side) not in walls_on_faces:
                raise ValueError(
                    f"fluid.boundaries: the inflow face {c.face!r} needs a particle wall on "
                    f"it (a plane wall at the domain's {c.face} face), or the particles "
                    f"fall out through the distributor")

    def _face_of(self, wall):
        """(axis, side) of the domain face a plane wall lies on, else None."""
        if not isinstance(wall, PlaneWall):
            return None
        n = np.asarray(wall.normal, dtype=np.float64)
        axis = int(np.argmax(np.abs(n)))
        if abs(abs(n[axis]) - 1.0) > 1e-12:
            return None
        side = 0 if n[axis] > 0 else 1
        face = self.grid.lo[axis] if side == 0 else self.grid.hi[axis]
        size = max(1.0, float(np.max(np.abs(np.r_[self.grid.lo, self.grid.hi]))))
        if abs(float(wall.point[axis]) - face) > 1e-9 * size:
            return None
        return axis, side

    # -- transfer -------------------------------------------------------------------------------
    def _args(self):
        g = self.grid
        return g.lo, g.h, g.cells, g.periodic

    def deposit_field(self, x, values) -> np.ndarray:
        """Filtered deposition of particle ``values`` (n, k) at positions ``x`` (n, 3) [m],
        per cell volume: (nx, ny, nz, k) [unit of values / m^3]."""
        out = np.zeros(tuple(int(c) for c in self.grid.cells) + (values.shape[1],))
        if x.shape[0]:
            deposit(x, np.ascontiguousarray(values), *self._args(), out)
        out /= self.grid.cell_volume
        return diffusion_filter(out, self.grid.h, self.grid.periodic, self.filter_width)

    def interpolate_field(self, x, field, filtered: bool = True) -> np.ndarray:
        """``field`` (nx, ny, nz[, k]) at positions ``x`` (n, 3) [m]: (n, k), filtered first
        unless ``filtered`` is False (the adjoint of :meth:`deposit_field`)."""
        field = field if field.ndim == 4 else field[..., None]
        if filtered:
            field = diffusion_filter(field, self.grid.h, self.grid.periodic,
                                     self.filter_width)
        out = np.zeros((x.shape[0], field.shape[3]))
        if x.shape[0]:
            interpolate(x, np.ascontiguousarray(field), *self._args(), out)
        return out

    def gas_fraction(self, x, radius) -> tuple[np.ndarray, int]:
        """eps (nx, ny, nz) of particles at ``x`` with ``radius`` (clipped at eps_min) and
        the number of cells clipped."""
        volume = (4.0 / 3.0) * math.pi * radius ** 3
        eps = 1.0 - self.deposit_field(x, volume[:, None])[..., 0]
        low = eps < self.eps_min
        return np.where(low, self.eps_min, eps), int(low.sum())

    # -- one fluid step -------------------------------------------------------------------------
    def step(self, sim, t_end: float) -> float:
        """One fluid step from ``sim.time`` toward ``t_end`` [s] (module docstring), the
        particles sub-stepped to its end; returns the step's dt_f [s] (0: ``sim.time`` is
        within the landing tolerance 1e-12 max(1, |t_end|) of ``t_end``, no step)."""
        euler = self._check_scheme(sim.integrator)
        st = sim.state
        t = sim.time
        if math.isfinite(t_end) and t_end - t <= landing_tolerance(t_end):
            # landed already, within the round-off tolerance of Simulation.advance_to (whose
            # particle landing may stop that far short): a sliver step would divide the
            # gas-fraction rate by it (measured: dt B / m = 209 at t = 33 s of the Müller bed)
            return 0.0
        x, v, radius = st.x, st.v, st.radius
        clock = time.perf_counter
        started = clock()
        why = self.resolution_problem(radius)
        if why is not None:
            raise SimulationError(why)
        eps, clipped = self.gas_fraction(x, radius)
        self.clipped_cells = clipped
        if clipped > MAX_CLIPPED_FRACTION * eps.size:
            raise SimulationError(
                f"{clipped} of {eps.size} fluid cells have a gas fraction below fluid.eps_min "
                f"= {self.eps_min:g} at t = {t:.6g} s (more than "
                f"{100 * MAX_CLIPPED_FRACTION:g} %): the particles are packed denser than "
                f"the grid resolves; use coarser fluid.cells or a fluid.filter_width")
        if self.gas.steps == 0:
            self.gas.initialize(eps, t)
        tick = clock()
        self.timings["deposit"] += tick - started
        eps_p = self.interpolate_field(x, eps, filtered=False)[:, 0]
        u_p = self.interpolate_field(x, self.gas.u)
        b = np.zeros(st.n)
        if st.n:
            drag_coefficients(self.law, eps_p, u_p, np.ascontiguousarray(v), radius,
                              float(self.density), float(self.viscosity), b)
        if st.n:            # before anything changes: a failed run loses nothing
            stiff = sim.dt * b / st.mass
            worst = int(np.argmax(stiff))
            if stiff[worst] > 1.0:
                raise SimulationError(
                    f"particle id {int(st.id[worst])}: its drag relaxes its velocity in "
                    f"{st.mass[worst] / b[worst]:.3g} s, less than the particle time step "
                    f"{sim.dt:.3g} s (dt B/m = {stiff[worst]:.3g} > 1) at t = {t:.6g} s: "
                    f"reduce dt (or tcoll_ratio's step) or use larger particles")
        if self.law == DRAG_TGS and not self._warned_range and st.n:
            self._check_tgs_range(eps_p, u_p, v, radius, t)
        tock = clock()
        self.timings["drag"] += tock - tick
        sources = self.deposit_field(x, np.column_stack([b, b[:, None] * v, -st.fluid_impulse]))
        s_p, s_c, gap = sources[..., 0], sources[..., 1:4], sources[..., 4:7]
        self.s_p, self.s_c = s_p, s_c
        tick = clock()
        self.timings["deposit"] += tick - tock
        remaining = t_end - t
        dt_f = self.gas.stable_dt()
        if dt_f * (1.0 + 1e-9) >= remaining:
            dt_f = remaining
        elif 2.0 * dt_f > remaining:
            dt_f = 0.5 * remaining          # two even steps rather than a sliver at the end
        self.last = self.gas.advance(dt_f, t, eps, s_p, s_c, gap)
        tock = clock()
        self.timings["gas"] += tock - tick
        volume = (4.0 / 3.0) * math.pi * radius ** 3
        both = self.interpolate_field(x, np.concatenate([self.gas.u, self.gas.grad_p], axis=-1))
        u_p, grad_p = both[:, 0:3], both[:, 3:6]
        c = b[:, None] * u_p - volume[:, None] * grad_p
        st.fluid_coefficient[:] = b
        st.fluid_force[:] = c
        st.fluid_impulse[:] = -dt_f * (c - b[:, None] * v)
        sim.system.touch()          # new coefficients: a force cached on the version is stale
        tick = clock()
        self.timings["interpolate"] += tick - tock
        steps_before = sim.step_count
        self.term.collect[0] = 1.0 if euler else 0.0       # the adaptive scheme books on commit
        self.booking = not euler
        try:
            sim.advance_particles_to(t + dt_f if dt_f != remaining else t_end)
        finally:
            self.term.collect[0] = 0.0
            self.booking = False
        self.timings["particles"] += clock() - tick
        self.sub_steps += sim.step_count - steps_before
        self.steps += 1
        if self.averaging_start is not None and t >= self.averaging_start - 1e-12:
            self._accumulate(sim, dt_f)
        return dt_f

    def _accumulate(self, sim, dt_f: float) -> None:
        """Add the step's gas (at its end) and solids (at the step's end) times dt_f to the
        time integrals."""
        st = sim.state
        solids = self.deposit_field(st.x, np.column_stack([st.mass, st.mass[:, None] * st.v]))
        gas = self.gas
        if self.averages is None:
            self.averages = {"time": np.zeros(1), "eps": np.zeros_like(gas.eps),
                             "velocity": np.zeros_like(gas.u), "pressure": np.zeros_like(gas.p),
                             "solids_mass": np.zeros_like(gas.p),
                             "solids_momentum": np.zeros_like(gas.u)}
        a = self.averages
        a["time"] += dt_f
        a["eps"] += dt_f * gas.eps
        a["velocity"] += dt_f * gas.u
        a["pressure"] += dt_f * gas.p
        a["solids_mass"] += dt_f * solids[..., 0]
        a["solids_momentum"] += dt_f * solids[..., 1:4]

    def means(self) -> dict | None:
        """Time means since ``averaging_start`` (None before any): eps, velocity [m/s],
        pressure [Pa], solids_velocity (mass-weighted [m/s], 0 where no solids passed),
        and 'time' [s], the length of the window."""
        a = self.averages
        if a is None or a["time"][0] <= 0:
            return None
        t = float(a["time"][0])
        mass = a["solids_mass"]
        solids = np.where(mass[..., None] > 0, a["solids_momentum"] / np.where(
            mass > 0, mass, 1.0)[..., None], 0.0)
        return {"eps": a["eps"] / t, "velocity": a["velocity"] / t,
                "pressure": a["pressure"] / t, "solids_velocity": solids, "time": t}

    @staticmethod
    def _check_scheme(integrator) -> bool:
        """True for the Euler and multirate schemes (the fluid term collects its impulse in
        the kernels: every evaluation is an accepted step, and a multirate flight books its
        exact impulse; a multirate redo restores the impulse field), False for the adaptive
        scheme without a reused start force (its accepted steps are booked by
        :meth:`book_step`); ValueError otherwise (euler-free among them)."""
        from ..integrators.adaptive import AdaptiveIntegrator
        from ..integrators.euler import EulerIntegrator
        from ..integrators.free_flight import EulerFreeIntegrator
        if isinstance(integrator, EulerFreeIntegrator):
            raise ValueError("scheme: 'euler-free' does not take a fluid (its free-flight "
                             "steps predict contact onsets under gravity alone); use "
                             "'euler', 'multirate' or 'adaptive'")
        if isinstance(integrator, EulerIntegrator):
            return True
        if isinstance(integrator, AdaptiveIntegrator) and not integrator.reuse_force:
            return False
        raise ValueError(
            f"scheme: the fluid coupling needs the Euler scheme or "
            f"AdaptiveIntegrator(reuse_force=False) (a reused start force is the corrector's "
            f"force of the step before, at another velocity), not {integrator.name!r}"
            f"{' with reuse_force=True' if isinstance(integrator, AdaptiveIntegrator) else ''}")

    def book_step(self, sim, result, released_kin) -> None:
        """After an accepted step (``Simulation._commit``) of the adaptive scheme inside a
        fluid step (:attr:`booking`): add its fluid impulse to ``fluid_impulse``. Heun's
        update applies (F(v^n) + F(v*)) dt / 2 with F linear in v and v* the predicted
        velocity (``result.extra["predicted"]``), so the impulse is dt (C - B (v^n + v*) / 2)
        [N s], exactly. The Euler scheme collects in the kernel instead (nothing to do)."""
        if not self.booking:
            return
        st = sim.state
        v0 = released_kin[1][:st.n]
        v1 = result.extra["predicted"][1][:st.n]
        st.fluid_impulse[:] += result.dt * (st.fluid_force - st.fluid_coefficient[:, None]
                                            * (0.5 * (v0 + v1)))

    def _check_tgs_range(self, eps_p, u_p, v, radius, t) -> None:
        """Warn once when some particle's solid fraction or Reynolds number lies outside
        :data:`TGS_RANGE`."""
        phi = 1.0 - eps_p
        re = eps_p * self.density * 2.0 * radius * np.linalg.norm(u_p - v, axis=1) / \
            self.viscosity
        (plo, phi_hi), (rlo, rhi) = TGS_RANGE["phi"], TGS_RANGE["Re"]
        outside = (phi < plo) | (phi > phi_hi) | (re < rlo) | (re > rhi)
        if np.any(outside):
            self._warned_range = True
            warnings.warn(
                f"fluid.drag = 'tgs': {int(outside.sum())} of {outside.size} particles at t = "
                f"{t:.6g} s lie outside the law's fitted range (solid fraction {plo}-{phi_hi}, "
                f"Re {rlo}-{rhi:g}; here phi {phi.min():.3g}-{phi.max():.3g}, Re "
                f"{re.min():.3g}-{re.max():.3g}); warned once per run", DragRangeWarning,
                stacklevel=3)

    def resolution_problem(self, radius) -> str | None:
        """Why particles of ``radius`` (n,) [m] cannot be resolved by this grid (cells under
        1.5 diameters without a filter of at least 2 diameters), or None."""
        if radius.shape[0] == 0:
            return None
        d = 2.0 * float(radius.max())
        h = float(np.min(self.grid.h))
        if h < 1.5 * d and self.filter_width < 2.0 * d:
            return (f"fluid.cells: cells of {h:.3g} m are smaller than 1.5 particle diameters "
                    f"({1.5 * d:.3g} m) and fluid.filter_width = {self.filter_width:g} m is "
                    f"below 2 diameters ({2 * d:.3g} m): the deposited gas fraction would be "
                    f"noise; use fewer cells or a filter_width of at least {2 * d:.3g} m")
        return None

    # -- budgets and monitors -------------------------------------------------------------------
    def momentum_gap(self, sim) -> np.ndarray:
        """The particles' pending momentum gap [kg m/s] (3,): owed to the gas next step."""
        return sim.state.fluid_impulse.sum(axis=0)

    def bed_pressure_drop(self) -> float:
        """Mean pressure on the inflow face (extrapolated linearly from the two cell layers
        next to it) minus the outlet's pressure [Pa]; nan without an inflow and an outlet.
        Includes the gas's own weight."""
        bc = self.gas.bc
        inflow = [c for c in bc.faces.values() if c.kind == "inflow"]
        outlet = [c for c in bc.faces.values() if c.kind == "outlet"]
        if not inflow or not outlet:
            return math.nan
        c = inflow[0]
        m = self.gas.p.shape[c.axis]
        first = float(np.take(self.gas.p, [0 if c.side == 0 else m - 1], axis=c.axis).mean())
        if m < 2:
            return first - outlet[0].pressure
        second = float(np.take(self.gas.p, [1 if c.side == 0 else m - 2], axis=c.axis).mean())
        return first + 0.5 * (first - second) - outlet[0].pressure

    def diagnostics(self) -> dict:
        return {"fluid_steps": self.steps,
                "fluid_dt": math.nan if self.gas.dt is None else self.gas.dt,
                "poisson_iterations": self.last["iterations"],
                "continuity_residual": self.last["continuity_residual"],
                "gas_inflow_kg_s": self.density * self.gas.inflow(),
                "gas_outflow_kg_s": self.density * (self.gas.inflow() + self.last["outflow"]),
                "bed_pressure_drop": self.bed_pressure_drop(),
                "clipped_cells": self.clipped_cells}

    def state_dict(self) -> dict:
        d = self.gas.state_dict()
        d["coupling"] = np.array([self.steps, self.clipped_cells], dtype=np.int64)
        for key, value in self.gas.solver.state_dict().items():
            d[f"solver_{key}"] = value
        if self.averages is not None:
            for key, value in self.averages.items():
                d[f"average_{key}"] = value.copy()
        return d

    def check_state_dict(self, d: dict) -> str | None:
        if "coupling" not in d or "solver_counters" not in d:
            return "missing datasets '/fluid/coupling' or '/fluid/solver_counters'"
        return self.gas.check_state_dict(d)

    def load_state_dict(self, d: dict) -> None:
        self.gas.load_state_dict(d)
        self.steps, self.clipped_cells = (int(v) for v in np.asarray(d["coupling"]))
        averages = {k[len("average_"):]: np.array(v, dtype=np.float64)
                    for k, v in d.items() if k.startswith("average_")}
        self.averages = averages or None
        solver = {k[len("solver_"):]: v for k, v in d.items() if k.startswith("solver_")}
        self.gas.solver.load_state_dict(solver, self.grid.h, self.grid.periodic,
                                        self.gas.bc.pressure_faces())
