"""Symplectic (semi-implicit) Euler, the MFiX DEM default (Garg et al. 2012, eq. 2.13):

    v^{n+1} = v^n + (F^n / m) dt,    x^{n+1} = x^n + v^{n+1} dt,
    w^{n+1} = w^n + (T^n / I) dt

with F^n including every force term at x^n (gravity, walls, meshes). First order globally; its
error on a collision is measured in tests/validation/test_binary_lsd.py. One step is one force
evaluation fused with the update (``backend.euler_step``).
"""

from __future__ import annotations

import math

from .base import StepResult, landing_step


class EulerIntegrator:
    """The fixed-step scheme: dt = ``dt`` [s] if given, else the system's default
    (shortest collision time / tcoll_ratio)."""

    name = "euler"
    runs_move_walls = True
    """Its runs of steps (``advance_steps``) move the moving plane walls with each step (the
    backend's loop advances their rows), so a moving piston does not force one call per
    step."""

    def __init__(self, dt: float | None = None):
        if dt is not None and not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be > 0 s, got {dt}")
        self.fixed_dt = None if dt is None else float(dt)
        self._kin = None
        self._loads = None

    def attach(self, system) -> None:
        """Nothing to check: the scheme supports every wall and term."""

    def next_dt(self, system) -> float:
        return self.fixed_dt if self.fixed_dt is not None else system.dt_default

    def landing_limit(self, remaining: float, system) -> float | None:
        return landing_step(remaining, self.next_dt(system))

    def _buffers(self, backend, n: int):
        if self._kin is None or self._kin[0].shape[0] != n:
            self._kin = backend.new_kinematics(n)
            self._loads = backend.new_loads(n)
        return self._kin, self._loads

    def advance(self, system, backend, terms, dt_limit: float | None = None,
                dt: float | None = None) -> StepResult:
        step = float(dt) if dt is not None else self.next_dt(system)
        if dt_limit is not None:
            step = min(step, dt_limit)
        kin, loads = self._buffers(backend, system.state.n)
        stats, scan = backend.euler_step(system, terms, step, kin, loads)
        return StepResult(step, kin, loads, stats, float(scan[0]), bool(scan[1] > 0),
                          bool(scan[2] > 0))

    def advance_steps(self, system, backend, terms, k_max: int, t: float, t_stop: float,
                      t_end: float, eps_end: float, disp2_limit: float, overlap_limit: float,
                      dt: float | None = None) -> StepResult:
        """Up to ``k_max`` steps from time ``t`` [s] in one backend call
        (``backend.euler_steps``: it stops before ``t_stop`` and after a step that the
        Simulation must check or rebuild after; its last step may be the landing step on
        ``t_end``, the one :meth:`landing_limit` gives, so that a run to a time ends without
        a call of its own for it). The steps are taken in place: the new state is already in
        the state's arrays (``in_place``)."""
        step = float(dt) if dt is not None else self.next_dt(system)
        k, t_new, stats, scan = backend.euler_steps(
            system, terms, step, k_max, t, t_stop, t_end, eps_end, disp2_limit,
            overlap_limit, land=True)
        return StepResult(step, backend.kinematics(system), backend.loads(system), stats,
                          float(scan[0]), bool(scan[1] > 0), bool(scan[2] > 0),
                          force_evaluations=k, steps=k, end_time=t_new, in_place=True,
                          walls_moved=True)

    def committed(self, system, result: StepResult, released_kin, released_loads) -> None:
        """The state's previous arrays become the next step's trial buffers."""
        self._kin, self._loads = released_kin, released_loads

    def invalidate(self) -> None:
        """Nothing is cached across steps."""

    def state_dict(self, system=None) -> dict:
        return {"scheme": self.name}

    def load_state_dict(self, d: dict, system, backend=None) -> None:
        if d.get("scheme", self.name) != self.name:
            raise ValueError(f"integrator state of scheme {d.get('scheme')!r}, expected "
                             f"{self.name!r}")

    def diagnostics(self) -> dict:
        return {}
