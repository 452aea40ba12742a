"""The gas phase: volume-averaged incompressible Navier-Stokes on the uniform cell-centred grid
(issue 13; model A of MFiX-DEM, Garg et al. 2012; MFIX-Exa's "Fluid Equations"):

    d(eps)/dt + div(eps u) = 0
    d(eps rho u)/dt + div(eps rho u u) = -eps grad p + div(eps mu grad u) + eps rho g + f

with f the particles' force on the gas per volume: the implicit drag S_c - S_p u
(S_p = sum B_i w_i / V_c [kg/(m^3 s)], S_c = sum B_i v_i w_i / V_c [N/m^3], deposited) and
the previous step's momentum gap (:mod:`grainflow.fluid.coupling`). The viscous stress is
mu eps grad u: the transpose part of the deviatoric stress, which vanishes for a uniform
eps and a solenoidal u, is left out.

One step of dt [s], from the gas fraction eps^n deposited at the particles' positions at t^n,
the previous step's eps^(n-1) (with which the gas momentum eps^(n-1) rho u^n is weighted)
and the face fluxes F^n = (eps u)_f of the previous projection:

1. predictor, conservative, explicit advection and viscosity, point-implicit drag:
   (eps^n rho + dt S_p) u* = eps^(n-1) rho u^n + dt (-div(rho F^n u_f) + div(eps mu grad u^n)
   + eps^n rho g + S_c) + J (J: the gap impulse per volume [N s/m^3]); u_f is the limited
   second-order upwind value (MUSCL with the minmod limiter) on the side F^n comes from;
2. MAC projection, one 7-point Poisson solve for p^(n+1):
   div(sigma grad p) = div((eps u*)_f) + (eps^n - eps^(n-1)) / dt, sigma = eps a with
   a = eps dt / (eps rho + dt S_p) (so the correction respects the implicit drag; MFIX-Exa's
   ``use_drag_coeff_in_proj_gp``); (eps u*)_f and sigma_f are face averages of the cells;
   the eps-rate term can be switched off (MFIX-Exa omits it). F^(n+1) = (eps u*)_f -
   sigma_f (grad p)_f satisfies the discrete continuity equation exactly (to the solver's
   tolerance);
3. cell correction u^(n+1) = u* - a G p, G p the average of the cell's two face gradients
   per axis. On a face with a prescribed flux (wall, inflow) the face gradient is the one
   that brings the cell's own predicted flux to the prescribed one, ((eps u*)_c - F_b) /
   sigma_c: the wall's reaction, which holds a column of gas (or a bed) up without a
   spurious flow in the cells next to the wall.

The time step (:meth:`GasSolver.stable_dt`) is MFIX-Exa's and incflo's convective + viscous +
forcing rule, dt = 2 cfl / (c + v + sqrt((c + v)^2 + 4 f)), with c = max sum_d |u_d| / h_d,
v = 2 (mu / rho) sum_d 1 / h_d^2, f = max sum_d |a_d| / h_d (a: the gas's net acceleration
of the last step), capped by ``dt_max``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .boundaries import Boundaries
from .pressure import PressureSolver


def _minmod(a, b):
    return np.where(a * b > 0.0, np.where(np.abs(a) < np.abs(b), a, b), 0.0)


def _slab(a, axis, start, stop):
    sl = [slice(None)] * a.ndim
    sl[axis] = slice(start, stop)
    return a[tuple(sl)]


class GasSolver:
    """The gas of module docstring on ``grid`` (:class:`~grainflow.fluid.grid.FluidGrid`) with
    ``boundaries`` (:class:`~grainflow.fluid.boundaries.Boundaries`), density ``rho``
    [kg/m^3], viscosity ``mu`` [Pa s], gravity ``g`` (3,) [m/s^2], the pressure solve
    ``solver`` (:class:`~grainflow.fluid.pressure.PressureSolver`), ``cfl``, ``dt_max`` [s],
    ``eps_rate`` (the eps-rate term in the constraint) and the initial interstitial
    velocity ``initial_velocity`` (3,) [m/s].

    State (``state_dict``): u (nx, ny, nz, 3) [m/s], p (nx, ny, nz) [Pa], the face fluxes
    (superficial face velocities [m/s]) per axis, eps of the last step, the last dt [s] (the
    pressure solver's state is its own, stored beside it by the coupling)."""

    def __init__(self, grid, boundaries: Boundaries, rho: float, mu: float, g,
                 solver: PressureSolver | None = None, cfl: float = 0.5,
                 dt_max: float = 1e-3, eps_rate: bool = True, initial_velocity=(0.0, 0.0, 0.0)):
        if not (math.isfinite(rho) and rho > 0):
            raise ValueError(f"fluid.density: expected > 0 kg/m^3, got {rho!r}")
        if not (math.isfinite(mu) and mu > 0):
            raise ValueError(f"fluid.viscosity: expected > 0 Pa s, got {mu!r}")
        if not (0.0 < cfl <= 1.0):
            raise ValueError(f"fluid.cfl: expected 0 < cfl <= 1, got {cfl!r}")
        if not (math.isfinite(dt_max) and dt_max > 0):
            raise ValueError(f"fluid.dt_max: expected > 0 s, got {dt_max!r}")
        self.grid = grid
        self.bc = boundaries
        self.rho, self.mu = float(rho), float(mu)
        self.g = np.asarray(g, dtype=np.float64).reshape(3)
        self.solver = solver or PressureSolver()
        self.cfl, self.dt_max, self.eps_rate = float(cfl), float(dt_max), bool(eps_rate)
        shape = tuple(int(c) for c in grid.cells)
        self.u = np.empty(shape + (3,))
        self.u[...] = np.asarray(initial_velocity, dtype=np.float64).reshape(3)
        self.p = np.zeros(shape)
        self.eps = np.ones(shape)
        self.flux = [np.zeros(tuple(s + (1 if a == axis else 0) for a, s in enumerate(shape)))
                     for axis in range(3)]
        self.acceleration = np.zeros(shape + (3,))
        self.grad_p = np.zeros(shape + (3,))
        self.dt = None
        self.steps = 0
        self.timings = dict.fromkeys(("predictor", "poisson", "correct"), 0.0)
        """Wall time [s] per phase of :meth:`advance`: predictor (and the projection's
        right-hand side), poisson (the solve, its set-up in ``solver.timings``), correct."""
        self._fluxes_from_cells(self.eps, self.u, 0.0)

    # -- faces ----------------------------------------------------------------------------------
    def _face_average(self, cell: np.ndarray, axis: int) -> np.ndarray:
        """Faces (m + 1 along ``axis``) of a cell array: the mean of the two cells; the
        boundary faces take their cell's value (periodic: the wrapped pair)."""
        m = cell.shape[axis]
        if self.bc.periodic[axis]:
            idx = np.arange(-1, m) % m
            lo = np.take(cell, idx, axis=axis)
            hi = np.take(cell, np.arange(0, m + 1) % m, axis=axis)
        else:
            lo = np.take(cell, np.concatenate([[0], np.arange(m)]), axis=axis)
            hi = np.take(cell, np.concatenate([np.arange(m), [m - 1]]), axis=axis)
        return 0.5 * (lo + hi)

    def _prescribed_faces(self, axis: int):
        """The boundary faces of ``axis`` with a prescribed flux: [(side, face index, value
        at t)]; walls and inflows."""
        if self.bc.periodic[axis]:
            return []
        m = self.grid.cells[axis]
        out = []
        for side, f in ((0, 0), (1, m)):
            c = self.bc.condition(axis, side)
            if c.kind != "outlet":
                out.append((side, f))
        return out

    def _fluxes_from_cells(self, eps, u, t) -> None:
        for axis in range(3):
            f = self._face_average(eps * u[..., axis], axis)
            for side, face in self._prescribed_faces(axis):
                _slab(f, axis, face, face + 1)[...] = self.bc.normal_flux(axis, side, t)
            self.flux[axis] = f

    def initialize(self, eps, t: float = 0.0) -> None:
        """Start from the gas fraction ``eps`` (nx, ny, nz) of the particles at time ``t``
        [s] (before the first step): the gas's momentum is weighted with it and the first
        step's eps-rate term is zero (without this, the first step would see the particles
        appear: a rate (eps - 1) / dt)."""
        self.eps = np.array(eps, dtype=np.float64)
        self._fluxes_from_cells(self.eps, self.u, t)

    # -- time step ------------------------------------------------------------------------------
    def stable_dt(self) -> float:
        """The CFL time step of the module docstring [s]."""
        h = self.grid.h
        conv = float(np.max(np.sum(np.abs(self.u) / h, axis=-1)))
        visc = 2.0 * self.mu / self.rho * float(np.sum(1.0 / h ** 2))
        forc = float(np.max(np.sum(np.abs(self.acceleration) / h, axis=-1)))
        cv = conv + visc
        dt = 2.0 * self.cfl / (cv + math.sqrt(cv * cv + 4.0 * forc))
        return min(dt, self.dt_max)

    # -- one step -------------------------------------------------------------------------------
    def momentum_rhs(self, eps, t) -> np.ndarray:
        """-div(rho F u_f) + div(eps mu grad u) per volume [N/m^3] (nx, ny, nz, 3), from the
        current u and face fluxes."""
        h = self.grid.h
        rhs = np.zeros_like(self.u)
        for axis in range(3):
            m = self.u.shape[axis]
            up = self.bc.padded(self.u, eps, axis, t)
            ll, left = _slab(up, axis, 0, m + 1), _slab(up, axis, 1, m + 2)
            right, rr = _slab(up, axis, 2, m + 3), _slab(up, axis, 3, m + 4)
            flux = self.flux[axis][..., None]
            from_left = left + 0.5 * _minmod(left - ll, right - left)
            from_right = right - 0.5 * _minmod(right - left, rr - right)
            face_u = np.where(flux > 0.0, from_left, from_right)
            if not self.bc.periodic[axis]:
                for side, face in ((0, 0), (1, m)):
                    c = self.bc.condition(axis, side)
                    if c.kind == "inflow":
                        cell = 0 if side == 0 else m - 1
                        e = _slab(eps, axis, cell, cell + 1)[..., None]
                        _slab(face_u, axis, face, face + 1)[...] = c.superficial_velocity(t) / e
            eps_face = self._face_average(eps, axis)[..., None]
            total = self.rho * flux * face_u - self.mu * eps_face * (right - left) / h[axis]
            rhs -= (_slab(total, axis, 1, m + 1) - _slab(total, axis, 0, m)) / h[axis]
        return rhs

    def advance(self, dt: float, t: float, eps, s_p, s_c, impulse=None) -> dict:
        """One step of ``dt`` [s] from time ``t`` [s] (module docstring) with the deposited
        gas fraction ``eps`` (nx, ny, nz), drag coefficient ``s_p`` (nx, ny, nz)
        [kg/(m^3 s)], drag source ``s_c`` (nx, ny, nz, 3) [N/m^3] and gap impulse
        ``impulse`` (nx, ny, nz, 3) [N s/m^3] or None. Returns the step's numbers: Poisson
        iterations, the largest continuity residual [1/s], the net outflow [m^3/s]."""
        clock = time.perf_counter
        started = clock()
        rho, h = self.rho, self.grid.h
        eps = np.asarray(eps, dtype=np.float64)
        eps_old = self.eps
        momentum = eps_old[..., None] * rho * self.u
        forcing = self.momentum_rhs(eps, t) + (eps * rho)[..., None] * self.g + s_c
        numerator = momentum + dt * forcing
        if impulse is not None:
            numerator = numerator + impulse
        inertia = eps * rho + dt * s_p
        u_star = numerator / inertia[..., None]
        a = eps * dt / inertia
        t_new = t + dt
        # projection
        pre, sigma = [], []
        divergence = np.zeros_like(eps)
        for axis in range(3):
            f = self._face_average(eps * u_star[..., axis], axis)
            s = self._face_average(eps * a, axis)
            for side, face in self._prescribed_faces(axis):
                _slab(f, axis, face, face + 1)[...] = self.bc.normal_flux(axis, side, t_new)
            m = eps.shape[axis]
            divergence += (_slab(f, axis, 1, m + 1) - _slab(f, axis, 0, m)) / h[axis]
            pre.append(f)
            sigma.append(s)
        b = divergence + ((eps - eps_old) / dt if self.eps_rate else 0.0)
        # without an outlet the solve is singular and removes b's mean itself (pressure.py)
        before = self.solver.iterations
        tick = clock()
        self.timings["predictor"] += tick - started
        p = self.solver.solve(sigma, b, h, self.bc.periodic, self.bc.pressure_faces(),
                              guess=self.p)
        tock = clock()
        self.timings["poisson"] += tock - tick
        grad = np.zeros_like(self.u)
        for axis in range(3):
            face_grad = self._face_gradient(p, axis)
            for side, face in self._prescribed_faces(axis):
                cell = 0 if side == 0 else eps.shape[axis] - 1
                own = _slab(eps * u_star[..., axis], axis, cell, cell + 1)
                _slab(face_grad, axis, face, face + 1)[...] = (
                    (own - self.bc.normal_flux(axis, side, t_new))
                    / _slab(eps * a, axis, cell, cell + 1))
            new_flux = pre[axis] - sigma[axis] * face_grad
            for side, face in self._prescribed_faces(axis):
                _slab(new_flux, axis, face, face + 1)[...] = _slab(pre[axis], axis, face,
                                                                   face + 1)
            self.flux[axis] = new_flux
            m = eps.shape[axis]
            grad[..., axis] = 0.5 * (_slab(face_grad, axis, 0, m) + _slab(face_grad, axis, 1,
                                                                            m + 1))
        u_new = u_star - a[..., None] * grad
        self.acceleration = (u_new - self.u) / dt
        self.u, self.p, self.grad_p, self.eps = u_new, p, grad, eps.copy()
        self.dt = float(dt)
        self.steps += 1
        self.timings["correct"] += clock() - tock
        return {"iterations": self.solver.iterations - before,
                "continuity_residual": float(np.max(np.abs(self.continuity_residual(
                    eps_old, dt)))),
                "outflow": self.net_outflow()}

    def _face_gradient(self, p, axis: int) -> np.ndarray:
        """(grad p)_f along ``axis`` [Pa/m] on the m + 1 faces: central between cells, an
        outlet's value at distance h/2, wrapped on periodic axes (prescribed-flux faces are
        overwritten by the caller)."""
        h = self.grid.h[axis]
        m = p.shape[axis]
        if self.bc.periodic[axis]:
            lo = np.take(p, np.arange(-1, m) % m, axis=axis)
            hi = np.take(p, np.arange(0, m + 1) % m, axis=axis)
            return (hi - lo) / h
        lo = np.take(p, np.concatenate([[0], np.arange(m)]), axis=axis)
        hi = np.take(p, np.concatenate([np.arange(m), [m - 1]]), axis=axis)
        out = (hi - lo) / h
        for side, face in ((0, 0), (1, m)):
            c = self.bc.condition(axis, side)
            if c.kind == "outlet":
                cell = _slab(p, axis, 0, 1) if side == 0 else _slab(p, axis, m - 1, m)
                value = (cell - c.pressure) if side == 0 else (c.pressure - cell)
                _slab(out, axis, face, face + 1)[...] = value / (0.5 * h)
        return out

    # -- budgets --------------------------------------------------------------------------------
    def continuity_residual(self, eps_old, dt) -> np.ndarray:
        """(eps - eps_old) / dt + div F per cell [1/s] (0 to the solve's tolerance)."""
        h = self.grid.h
        res = (self.eps - eps_old) / dt if self.eps_rate else np.zeros_like(self.eps)
        for axis in range(3):
            m = self.eps.shape[axis]
            f = self.flux[axis]
            res = res + (_slab(f, axis, 1, m + 1) - _slab(f, axis, 0, m)) / h[axis]
        return res

    def net_outflow(self) -> float:
        """Volume flow of gas out of the box [m^3/s]: the faces' superficial velocities
        times their areas, outward positive."""
        h = self.grid.h
        total = 0.0
        for axis in range(3):
            if self.bc.periodic[axis]:
                continue
            area = float(np.prod(np.delete(h, axis)))
            m = self.eps.shape[axis]
            total += area * (float(_slab(self.flux[axis], axis, m, m + 1).sum())
                             - float(_slab(self.flux[axis], axis, 0, 1).sum()))
        return total

    def inflow(self) -> float:
        """Volume flow of gas entering through the inflow faces [m^3/s]."""
        h = self.grid.h
        total = 0.0
        for (axis, side), c in self.bc.faces.items():
            if c.kind != "inflow":
                continue
            area = float(np.prod(np.delete(h, axis)))
            m = self.eps.shape[axis]
            face = 0 if side == 0 else m
            flux = float(_slab(self.flux[axis], axis, face, face + 1).sum())
            total += area * (flux if side == 0 else -flux)
        return total

    def momentum(self) -> np.ndarray:
        """Gas momentum sum eps rho u V_c [kg m/s] (3,)."""
        return (self.eps[..., None] * self.rho * self.u).sum(axis=(0, 1, 2)) * \
            self.grid.cell_volume

    # -- state ----------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"u": self.u.copy(), "p": self.p.copy(), "eps": self.eps.copy(),
                "flux_x": self.flux[0].copy(), "flux_y": self.flux[1].copy(),
                "flux_z": self.flux[2].copy(), "acceleration": self.acceleration.copy(),
                "grad_p": self.grad_p.copy(),
                "scalars": np.array([np.nan if self.dt is None else self.dt, self.steps],
                                    dtype=np.float64)}

    def check_state_dict(self, d: dict) -> str | None:
        shape = self.p.shape
        want = {"u": shape + (3,), "p": shape, "eps": shape, "acceleration": shape + (3,),
                "grad_p": shape + (3,), "flux_x": self.flux[0].shape,
                "flux_y": self.flux[1].shape, "flux_z": self.flux[2].shape, "scalars": (2,)}
        for key, s in want.items():
            if key not in d:
                return f"missing dataset '/fluid/{key}'"
            a = np.asarray(d[key])
            if a.shape != s:
                return f"'/fluid/{key}' has shape {a.shape}, this case's grid needs {s}"
            if key != "scalars" and not np.all(np.isfinite(a)):
                return f"'/fluid/{key}' holds non-finite values"
        return None

    def load_state_dict(self, d: dict) -> None:
        why = self.check_state_dict(d)
        if why is not None:
            raise ValueError(why)
        self.u = np.array(d["u"], dtype=np.float64)
        self.p = np.array(d["p"], dtype=np.float64)
        self.eps = np.array(d["eps"], dtype=np.float64)
        self.flux = [np.array(d[k], dtype=np.float64) for k in ("flux_x", "flux_y", "flux_z")]
        self.acceleration = np.array(d["acceleration"], dtype=np.float64)
        self.grad_p = np.array(d["grad_p"], dtype=np.float64)
        dt, steps = (float(v) for v in d["scalars"])
        self.dt = None if math.isnan(dt) else dt
        self.steps = int(steps)          # the solver's counters: its own state_dict
