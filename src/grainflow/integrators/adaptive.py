"""Error-controlled adaptive time stepping of particles (DESIGN.md idea 1; issue 4).

The MFiX step (symplectic Euler) is the predictor of an embedded trapezoidal (Heun) pair:

    predictor   v* = v^n + a^n dt,             x* = x^n + v* dt,
                w* = w^n + alpha^n dt
    corrector   a* = a(x*, v*, w*, xi*, t + dt)
                v^{n+1} = v^n + (a^n + a*) dt / 2,   x^{n+1} = x^n + (v^n + v^{n+1}) dt / 2,
                w^{n+1} = w^n + (alpha^n + alpha*) dt / 2
    error       e = max_i max(|v_i^{n+1} - v_i*|, R_i |w_i^{n+1} - w_i*|) / U

a = F / m includes gravity and contact forces, alpha = T / I the angular acceleration; U [m/s]
is the velocity scale of the norm (below), so e and ``tol`` are dimensionless. The Euler
predictor is first order, so e ~ dt^2 (Hairer, Norsett & Wanner, *Solving ODEs I*, II.4) and the
controller (:class:`~grainflow.integrators.controller.StepController`) sets
dt_new = safety dt (tol / e)^(1/2) within limits. A step with e > reject_factor tol is redone
from the saved state with a smaller dt.

Nothing is committed by the integrator (the protocol of :mod:`grainflow.integrators.base`):
the predictor and corrector write to its own arrays, the corrector's springs go to the
backend's spring scratch, and the accepted try is returned as a
:class:`~grainflow.integrators.base.StepResult` that the Simulation commits (x, v, w, the
reused force, the springs, the walls, time and step counter). A rejected try leaves the
committed state bitwise unchanged (tests/unit/test_adaptive.py).

Which spring the corrector uses. The tangential spring xi obeys d xi / dt = v_t (projected on
the tangent plane, Coulomb-capped in :mod:`grainflow.physics.spring_dashpot`), so it is part of
the state that the Heun pair integrates. A force evaluation with spring step s reads an input spring H,
advances it by v_t s and evaluates the force *with the advanced spring*. The corrector is called
at (x*, v*, w*) with

    H = xi^n + (dt / 2) u^n,   s = dt / 2   ->   xi^{n+1} = xi^n + (u^n + v_t*) dt / 2,

the trapezoidal (Heun) spring at t + dt, which is also the spring of the corrector force a*;
u^n is the tangential velocity at the start of the step, taken as v_t* of the previous
accepted step, u^n = (xi^n - H_prev) / s_prev (the same approximation as the force reuse
below). Where no previous step is available (first step, after a neighbour-list rebuild, which
moves the slots), H = xi^n and s = dt: the spring of that one step is first order (local error
O(dt^2)). ``spring_order=1`` always does the latter. The start force a^n, when it must be
recomputed, is evaluated with xi^n itself (s = 0).

Force reuse. The corrector force a* of an accepted step is evaluated at (x*, v*, xi^{n+1}),
not at (x^{n+1}, v^{n+1}); since x^{n+1} - x* = (dt / 2) (v^{n+1} - v*) and v^{n+1} - v* is
the error estimate itself, reusing a* as the next step's a^n is exact when the error is zero
(free flight, gravity only, a constant force) and otherwise an approximation of relative size
O(e): an O(dt^3) local perturbation, which keeps the pair second order (measured in the tests)
and makes each step cost one force evaluation. ``reuse_force=False`` recomputes a^n at the
accepted state (exact Heun, two evaluations per step). a^n is also recomputed on the first
step and whenever the state was changed by anything but this integrator's last step (particles
added, removed or permuted, a restored checkpoint: the system's version counter then differs
from the one recorded at the commit; :meth:`AdaptiveIntegrator.invalidate` forces it).

Neighbour list. The predictor is fused with the displacement scan: if a trial x* has moved
more than skin / 2 from the list's reference positions, the list is rebuilt at the committed
x^n (which changes no particle data) and the predictor redone; if even then x* is beyond
skin / 2 the step is halved. dt_max also keeps every particle's free flight within
``skin_fraction`` of the skin per step.

Limits. dt_max = min(t_c / ``dt_max_tcoll``, ``skin_fraction`` skin / v_max) [s] (the first
stops a step from jumping over a whole contact: at dt <= t_c / 5 a pair moves less than the
largest overlap of its collision), dt_min = t_c / ``dt_min_tcoll`` [s], t_c the shortest
collision time of the pairs present (``system.t_collision``). Free flight (issue 14;
``free_flight=True``, the default): after a step whose corrector evaluation found no contact,
the earliest contact onset t_on is predicted from the committed state in closed form
(:mod:`grainflow.kernels.onset_body`: listed pairs and plane walls, gravity only); when
nothing touches and t_on > t_c / dt_max_tcoll, dt_max = min(``skin_fraction`` skin / v_max,
t_on): the contact cap is lifted and the step lands on the onset instead of being rejected
after it, the next trial step starting from the last in-contact step, or the default fixed
step t_c / tcoll_ratio before the first contact (``onset_landings`` counts them). Not with a fluid force, mesh walls or moving walls.

Norms. ``norm="absolute"`` (default): U is fixed (``velocity_scale``; default the largest
particle speed at construction, at least sqrt(|g| d_max) and 1e-6 m/s), so tol bounds the
velocity error per step in units of that speed. It is the default because it is the issue's
max_i |v^{n+1} - v*|, behaves the same in a cooling or settling system, and does not force dt
towards dt_min when everything comes to rest. ``norm="relative"``: U = max(v_rms(t^n),
1e-3 U_0), the current r.m.s. particle speed: the error relative to the present agitation
(useful for cooling systems, where it keeps the relative accuracy as the gas cools).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry.walls import COL_POINT, COL_VELOCITY
from ..kernels.records import C_BAD, C_DISP2, C_ERR, C_OUT, C_VMAX2, C_VSUM2
from .base import StepResult
from .controller import StepController
from .free_flight import ONSET_MARGIN, SKIN_MARGIN, free_flight_allowed, skin_time

NORMS = ("absolute", "relative")
DEFAULT_TOLERANCE = 3.0e-4
"""Default ``tol`` [-]: the largest round tolerance at which every engine validation case
passes with this scheme (docs/adaptive.md; at 1e-3 the 5 deg oblique impact misses)."""


class AdaptiveIntegrator:
    """Embedded symplectic-Euler / trapezoidal (Heun) integrator with step-size control.

    ``sim.integrator = AdaptiveIntegrator(tol=3e-4)``, then ``sim.step()`` /
    ``sim.run(time=...)`` / ``sim.advance_to(t)``.

    Parameters: ``tol`` [-] (target of the dimensionless error estimate, default
    :data:`DEFAULT_TOLERANCE` = 3e-4: a velocity error per step of 0.03 % of the velocity
    scale), ``controller`` (a :class:`StepController`; default one with ``tol``), ``norm``
    ("absolute" | "relative", see the module docstring), ``velocity_scale`` U [m/s], ``dt``
    [s] (first trial step; default the system's default dt, t_c / tcoll_ratio), ``adaptive``
    (False: fixed dt, every step accepted, for order studies), ``dt_min`` / ``dt_max`` [s]
    (override the defaults t_c / ``dt_min_tcoll`` and min(t_c / ``dt_max_tcoll``,
    ``skin_fraction`` skin / v_max)), ``reuse_force`` (default True), ``spring_order`` (2:
    trapezoidal spring, 1: backward-Euler spring), ``free_flight`` (default True: the
    free-flight limit of the module docstring; False: the t_c / dt_max_tcoll cap always).

    Counters (also in :meth:`diagnostics`): ``accepted``, ``rejected``, ``forced`` (accepted at
    dt_min above the tolerance), ``force_evaluations`` (by this integrator), ``skin_rebuilds``
    (list rebuilds forced by a trial state), ``last_error`` [-], ``last_dt`` [s] (last
    accepted step), ``dt`` [s] (next trial step).

    Reference: the scheme of DESIGN.md idea 1; Heun's method (Hairer et al., *Solving ODEs I*,
    II.1 and II.4).
    """

    name = "adaptive"
    ARRAYS = ("force", "torque", "h_prev", "wh_prev")

    def __init__(self, tol: float = DEFAULT_TOLERANCE, controller: StepController | None = None,
                 norm: str = "absolute", velocity_scale: float | None = None,
                 dt: float | None = None, adaptive: bool = True, dt_min: float | None = None,
                 dt_max: float | None = None, dt_min_tcoll: float = 1.0e4,
                 dt_max_tcoll: float = 5.0, skin_fraction: float = 0.25,
                 reuse_force: bool = True, spring_order: int = 2, free_flight: bool = True):
        if norm not in NORMS:
            raise ValueError(f"norm: expected one of {NORMS}, got {norm!r}")
        if spring_order not in (1, 2):
            raise ValueError(f"spring_order: expected 1 or 2, got {spring_order!r}")
        if not 0 < skin_fraction <= 0.5:
            raise ValueError(f"skin_fraction: must be in (0, 0.5], got {skin_fraction}")
        for name, val in (("dt", dt), ("dt_min", dt_min), ("dt_max", dt_max),
                          ("velocity_scale", velocity_scale)):
            if val is not None and not (math.isfinite(val) and val > 0):
                raise ValueError(f"{name}: must be > 0, got {val}")
        if not (dt_min_tcoll > 0 and dt_max_tcoll > 0):
            raise ValueError("dt_min_tcoll, dt_max_tcoll: must be > 0")
        self.controller = controller if controller is not None else StepController(tol=tol)
        if not adaptive:
            self.controller.enabled = False
        self.norm = norm
        self.reuse_force = bool(reuse_force)
        self.free_flight = bool(free_flight)
        self.spring_order = int(spring_order)
        self.skin_fraction = float(skin_fraction)
        self.user_dt_min, self.user_dt_max = dt_min, dt_max
        self.dt_min_tcoll, self.dt_max_tcoll = float(dt_min_tcoll), float(dt_max_tcoll)
        self.user_velocity_scale = velocity_scale
        self._velocity_scale: float | None = velocity_scale
        self.dt = float(dt) if dt is not None else None
        """Next trial step [s]; None until the first step (then the system's default dt)."""
        self.accepted = 0
        self.rejected = 0
        self.forced = 0
        self.force_evaluations = 0
        self.skin_rebuilds = 0
        self.scans = 0
        self.onset_landings = 0
        self._onset = None            # free-flight horizon [s] ahead (None: not free)
        self._onset_is_contact = False  # the horizon is a predicted contact onset
        self._contact_free = False    # the last accepted corrector evaluation had no contact
        self._contact_dt = None       # last accepted step while a contact was active [s]
        self.last_error = math.nan
        self.last_dt = math.nan
        self._vmax = math.nan
        self._vrms = math.nan
        self._force_version = None    # system version the stored start force belongs to
        self._spring_version = None   # (system version, list build) of the stored spring rate
        self._s_prev = 0.0
        self._landing_trial = None    # trial dt before a landing step cut it
        self._n = -1
        self.h_prev = self.h_in = self.wh_prev = self.wh_in = None

    # -- installation and bookkeeping ----------------------------------------------------------
    def attach(self, system) -> None:
        """Refuse what the scheme cannot integrate (called when it is installed)."""
        if system.meshes:
            raise ValueError("scheme 'adaptive' does not support triangle-mesh walls yet (their "
                             "keyed contact slots are not extrapolated by the corrector); use "
                             "scheme 'euler', or analytic walls (plane, cylinder, cone, disk)")

    def _alloc(self, system, backend) -> None:
        n = system.state.n
        self._n = n
        self.trial = backend.new_kinematics(n)
        self.out = backend.new_kinematics(n)
        self.trial_loads = backend.new_loads(n)
        nw = len(system.walls)
        self.wh_in, self.wh_prev = np.zeros((n, nw, 3)), np.zeros((n, nw, 3))
        self._alloc_pairs(system)

    def _alloc_pairs(self, system) -> None:
        shape = system.neighbors.history.shape
        self.h_in, self.h_prev = np.zeros(shape), np.zeros(shape)
        self._spring_version = None

    def invalidate(self) -> None:
        """Forget the stored start force and spring rate (call after editing the state)."""
        self._force_version = None
        self._spring_version = None
        self._contact_free = False

    def _spring_key(self, system):
        return (system.version, system.neighbors.rebuilds)

    @property
    def dt_min(self) -> float:
        """Smallest step [s]: the user's, else t_c / dt_min_tcoll (needs an attached run)."""
        if self.user_dt_min is not None:
            return self.user_dt_min
        return self._tc / self.dt_min_tcoll

    def dt_max_now(self, system) -> float:
        """Largest step [s] at the present state: the user's dt_max, else
        min(t_c / dt_max_tcoll, skin_fraction skin / v_max), and in free flight
        (:meth:`free_flight_limit`) the skin term and the predicted onset alone."""
        if self.user_dt_max is not None:
            return self.user_dt_max
        skin_cap = math.inf
        if math.isfinite(self._vmax) and self._vmax > 0:
            skin_cap = self.skin_fraction * system.neighbors.skin / self._vmax
        contact_cap = self._tc / self.dt_max_tcoll
        if self._onset is not None and self._onset > contact_cap:
            # nothing touches and nothing can before the onset: land on it
            return max(min(skin_cap, self._onset), self.dt_min)
        return max(min(contact_cap, skin_cap), self.dt_min)

    def free_flight_limit(self, system, backend, terms) -> None:
        """Free-flight limit (issue 14): after a step whose corrector evaluation found no
        contact, predict the earliest contact onset from the committed state
        (``backend.free_flight_scan``: listed pairs and plane walls in free flight under
        gravity); while nothing touches, the t_c / dt_max_tcoll cap is lifted and the step
        ends at the onset instead of being rejected after it. The horizon is also capped by
        the time in which the fastest particle could leave the skin (until then the listed
        pairs are all that can touch); when that is shorter than the contact cap, the list is
        rebuilt first. Not with a fluid force (not constant in free flight), mesh walls or
        moving walls (no onset is predicted)."""
        self._onset = None
        if not self.free_flight or not self._contact_free:
            return
        if not free_flight_allowed(system, terms):
            return
        nl = system.neighbors
        if not (nl.valid and nl.x_ref.shape[0] == system.state.n):
            return
        gmag = float(np.linalg.norm(system.gravity))
        contact_cap = self._tc / self.dt_max_tcoll
        for attempt in range(2):
            touching, onset, vmax, disp = backend.free_flight_scan(system, terms)
            self.scans += 1
            if touching:
                return
            # the prediction covers the listed pairs only: the step must also keep every
            # particle within skin / 2 of the list's reference positions
            t_skin = skin_time(SKIN_MARGIN * (0.5 * nl.skin - disp), vmax, gmag)
            if t_skin > contact_cap or onset <= t_skin or attempt == 1:
                break
            # the skin is nearly used up: rebuild at x^n (no particle data changes) and
            # predict again, so the onset of a pair that enters the list is seen
            backend.rebuild(system)
            self.skin_rebuilds += 1
            if system.neighbors.history.shape != self.h_in.shape:
                self._alloc_pairs(system)
            self._spring_version = None
        self._onset_is_contact = onset * ONSET_MARGIN <= t_skin
        self._onset = min(onset * ONSET_MARGIN, t_skin)

    def velocity_scale(self, system) -> float:
        """U [m/s] of the norm: the user's, else (fixed at the first step) the largest particle
        speed, at least sqrt(2 |g| r_max) and 1e-6 m/s."""
        if self._velocity_scale is None:
            st = system.state
            vmax = float(np.sqrt((st.v ** 2).sum(1)).max()) if st.n else 0.0
            g = float(np.linalg.norm(system.gravity))
            r = float(st.radius.max()) if st.n else 0.0
            self._velocity_scale = max(vmax, math.sqrt(2.0 * g * r), 1e-6)
        return self._velocity_scale

    def _scale(self, system) -> float:
        if self.norm == "relative" and math.isfinite(self._vrms):
            return max(self._vrms, 1e-3 * self.velocity_scale(system))
        return self.velocity_scale(system)

    def _update_speeds(self, v) -> None:
        v2 = (v * v).sum(1)
        self._vmax = float(np.sqrt(v2.max())) if v2.size else 0.0
        self._vrms = float(np.sqrt(v2.mean())) if v2.size else 0.0

    # -- protocol ------------------------------------------------------------------------------
    def next_dt(self, system) -> float:
        return self.dt if self.dt is not None else system.dt_default

    def landing_limit(self, remaining: float, system) -> float | None:
        """A step that would overshoot is cut to the remaining time, and a remainder between 1
        and 1.5 trial steps is split into two similar steps rather than leaving a tiny last
        one; after the landing the trial step grows back to what it was."""
        trial = self.next_dt(system)
        if remaining >= 1.5 * trial:
            return None
        self._landing_trial = trial
        return remaining if remaining <= trial else 0.5 * remaining

    def prepare(self, system, backend, terms) -> None:
        """Make the committed state ready for a try: scratch sized, start force a^n current
        (reused or recomputed). The neighbour list is valid at x^n (the Simulation checked)."""
        st = system.state
        if st.n == 0:
            raise ValueError("AdaptiveIntegrator: no particles to step")
        self._tc = float(system.t_collision)
        if self.dt is None:
            self.dt = float(system.dt_default)
        if st.n != self._n or len(system.walls) != self.wh_in.shape[1]:
            self._alloc(system, backend)
            self.invalidate()
        if system.neighbors.history.shape != self.h_in.shape:
            self._alloc_pairs(system)
        if self._force_version != system.version:
            # a^n at the committed state with the committed springs (s = 0) into state.force
            backend.forces(system, terms, 0.0, pair_out=self.h_in, wall_out=self.wh_in)
            self.force_evaluations += 1
            self._update_speeds(st.v)
            self._force_version = system.version
        if self._spring_version != self._spring_key(system) or self.spring_order == 1:
            self._spring_version = None

    def _spring_step(self, dt: float) -> tuple[float, float]:
        """(c, s) of the corrector's input spring H = xi + c (xi - H_prev) advanced by s
        (module docstring): (dt / (2 s_prev), dt / 2) when the previous step's spring rate is
        known, else (0, dt)."""
        if self._spring_version is not None and self._s_prev > 0:
            return 0.5 * dt / self._s_prev, 0.5 * dt
        return 0.0, dt

    def attempt(self, system, backend, terms, dt: float):
        """One try of a step of ``dt`` [s] from the committed state (after :meth:`prepare`).
        Returns (accepted, error [-], result or None). Changes no committed array."""
        half_skin2 = (0.5 * system.neighbors.skin) ** 2
        c, s = self._spring_step(dt)
        disp = backend.heun_predict(system, dt, self.trial, self.h_prev, self.h_in,
                                    self.wh_prev, self.wh_in, c)
        if not disp <= half_skin2:
            # rebuild at the committed x^n (springs carried by id), then predict again
            backend.rebuild(system)
            self.skin_rebuilds += 1
            if system.neighbors.history.shape != self.h_in.shape:
                self._alloc_pairs(system)
            self._spring_version = None
            c, s = self._spring_step(dt)
            disp = backend.heun_predict(system, dt, self.trial, self.h_prev, self.h_in,
                                        self.wh_prev, self.wh_in, c)
            if not disp <= half_skin2 and np.isfinite(disp) and dt > self.dt_min:
                return False, math.inf, None      # a step longer than skin / 2: shrink it
        rows = system.wall_rows
        vel = rows[:, COL_VELOCITY:COL_VELOCITY + 3]
        moving = vel.any()
        if moving:                          # walls at t + dt for the corrector force
            points0 = rows[:, COL_POINT:COL_POINT + 3].copy()
            rows[:, COL_POINT:COL_POINT + 3] += dt * vel
        try:
            stats, red = backend.heun_correct(system, terms, dt, s, self.trial,
                                              self.trial_loads, self.h_in, self.wh_in,
                                              self.out)
        finally:
            if moving:
                rows[:, COL_POINT:COL_POINT + 3] = points0
        self.force_evaluations += 1
        err = red[C_ERR] / self._scale(system)
        if not self.controller.accept(dt, err, self.dt_min):
            return False, err, None
        if self.controller.enabled and err > self.controller.reject_factor * self.controller.tol:
            self.forced += 1
        result = StepResult(dt, self.out, self.trial_loads if self.reuse_force else None,
                            stats, float(red[C_DISP2]), bool(red[C_BAD] > 0),
                            bool(red[C_OUT] > 0), error=err,
                            extra={"spring_step": s, "predicted": self.trial,
                                   "vmax2": float(red[C_VMAX2]),
                                   "vsum2": float(red[C_VSUM2])})
        return True, err, result

    def advance(self, system, backend, terms, dt_limit: float | None = None,
                dt: float | None = None) -> StepResult:
        """One accepted step (with as many rejected tries as needed); ``dt_limit`` [s] caps
        it. ``dt`` is refused: the controller chooses the step."""
        if dt is not None:
            raise ValueError("step: dt is chosen by the adaptive scheme; use a fixed-step "
                             "scheme (sim.integrator = EulerIntegrator()) for a given dt")
        evaluations0 = self.force_evaluations
        self.prepare(system, backend, terms)
        self.free_flight_limit(system, backend, terms)
        ctrl = self.controller
        step = min(self.dt, self.dt_max_now(system))
        on_onset = self._onset is not None and step == max(self._onset, self.dt_min)
        if dt_limit is not None:
            step = min(step, dt_limit)
        step = max(step, min(self.dt_min, dt_limit if dt_limit is not None else math.inf))
        tries = 0
        while True:
            tries += 1
            accepted, err, result = self.attempt(system, backend, terms, step)
            if accepted:
                break
            self.rejected += 1
            step = min(ctrl.propose(step, err, self.dt_min, self.dt_max_now(system),
                                    rejected=True),
                       0.5 * step if not math.isfinite(err) else 0.9 * step)
        result.tries = tries
        result.force_evaluations = self.force_evaluations - evaluations0
        self.last_error = err
        self.last_dt = step
        contacts = backend.contact_count(result.stats)
        self._contact_free = contacts == 0
        if contacts:
            self._contact_dt = step
        n = max(system.state.n, 1)
        self._vmax = math.sqrt(result.extra["vmax2"])
        self._vrms = math.sqrt(result.extra["vsum2"] / n)
        if ctrl.enabled:
            self.dt = ctrl.propose(step, err, self.dt_min, self.dt_max_now(system))
        elif dt_limit is None:
            self.dt = step
        if self._landing_trial is not None:
            if dt_limit is not None and (not ctrl.enabled or err <= ctrl.tol):
                self.dt = max(self.dt, self._landing_trial)
            self._landing_trial = None
        if on_onset and self._onset_is_contact and ctrl.enabled:
            # landed on a contact's start: begin it at the last in-contact step (or the
            # contact cap) rather than at the free-flight step grown meanwhile
            self.onset_landings += 1
            start = self._contact_dt if self._contact_dt is not None else \
                float(system.dt_default)
            self.dt = min(self.dt, start)
        return result

    def committed(self, system, result: StepResult, released_kin, released_loads) -> None:
        """After the Simulation committed ``result``: the state's previous arrays become
        scratch, the input springs of the accepted try become H_prev, and the reused force and
        the spring rate are keyed on the new system version."""
        self.out = released_kin
        self.h_prev, self.h_in = self.h_in, self.h_prev
        self.wh_prev, self.wh_in = self.wh_in, self.wh_prev
        self._s_prev = result.extra["spring_step"]
        self.accepted += 1
        if self.reuse_force:
            self.trial_loads = released_loads
            self._force_version = system.version
        else:
            self._force_version = None
        self._spring_version = self._spring_key(system)

    # -- checkpoint ------------------------------------------------------------------------------
    def state_dict(self, system=None) -> dict:
        """What lets a restart continue this integrator bitwise: the next trial dt, counters,
        velocity scale, the previous spring step s_prev and whether the stored start force and
        spring rate are current; arrays: the start force and torque a^n (reused by the next
        step) and the previous input springs H_prev (pair slots of the checkpointed neighbour
        list, and wall slots)."""
        d = {"scheme": self.name, "dt": self.dt, "accepted": self.accepted,
             "rejected": self.rejected, "forced": self.forced,
             "force_evaluations": self.force_evaluations,
             "skin_rebuilds": self.skin_rebuilds, "last_error": self.last_error,
             "last_dt": self.last_dt, "velocity_scale": self._velocity_scale,
             "s_prev": self._s_prev, "vmax": self._vmax, "vrms": self._vrms,
             "force_valid": False, "spring_valid": False,
             "contact_free": self._contact_free, "scans": self.scans,
             "onset_landings": self.onset_landings,
             "contact_dt": math.nan if self._contact_dt is None else self._contact_dt}
        if system is not None and self.h_prev is not None and self._n == system.state.n:
            st = system.state
            d["force_valid"] = self._force_version == system.version
            d["spring_valid"] = (self._spring_version == self._spring_key(system)
                                 and self.h_prev.shape == system.neighbors.history.shape)
            d.update({"force": st.force[: st.n].copy(), "torque": st.torque[: st.n].copy(),
                      "h_prev": self.h_prev, "wh_prev": self.wh_prev})
        return d

    def check_state_dict(self, d: dict, system) -> str | None:
        """Why ``d`` cannot be loaded into ``system`` (restored particles and list); None if
        it can."""
        if d.get("scheme") != self.name:
            return f"integrator state of scheme {d.get('scheme')!r}, expected {self.name!r}"
        arrays = {k: np.asarray(d[k]) for k in self.ARRAYS if k in d}
        if not arrays:
            return None if not (d.get("force_valid") or d.get("spring_valid")) else \
                "integrator arrays missing"
        missing = [k for k in self.ARRAYS if k not in arrays]
        if missing:
            return f"integrator arrays {missing} missing"
        n = system.state.n
        want = {"force": (n, 3), "torque": (n, 3),
                "h_prev": tuple(system.neighbors.history.shape),
                "wh_prev": (n, len(system.walls), 3)}
        for k, shape in want.items():
            if tuple(arrays[k].shape) != shape:
                return (f"integrator array {k!r} has shape {tuple(arrays[k].shape)}, "
                        f"expected {shape}")
            if not np.all(np.isfinite(arrays[k])):
                return f"integrator array {k!r} holds non-finite values"
        return None

    def load_state_dict(self, d: dict, system, backend) -> None:
        """Inverse of :meth:`state_dict`, after the system (particles, list, time) is
        restored; ``d`` checked by :meth:`check_state_dict`."""
        why = self.check_state_dict(d, system)
        if why is not None:
            raise ValueError(why)
        st = system.state
        self._alloc(system, backend)
        self.dt = d["dt"]
        for k in ("accepted", "rejected", "forced", "force_evaluations", "skin_rebuilds"):
            setattr(self, k, int(d[k]))
        self.last_error, self.last_dt = d["last_error"], d["last_dt"]
        if self.user_velocity_scale is None:
            self._velocity_scale = d["velocity_scale"]
        self._s_prev = d["s_prev"]
        self._vmax, self._vrms = d["vmax"], d["vrms"]
        self._contact_free = bool(d.get("contact_free", False))
        self.scans = int(d.get("scans", 0))
        self.onset_landings = int(d.get("onset_landings", 0))
        contact_dt = d.get("contact_dt", math.nan)
        self._contact_dt = None if not math.isfinite(contact_dt) else float(contact_dt)
        arrays = {k: d[k] for k in self.ARRAYS if k in d}
        self._force_version = None
        self._spring_version = None
        if arrays:
            np.copyto(self.h_prev, arrays["h_prev"])
            np.copyto(self.wh_prev, arrays["wh_prev"])
            if d["force_valid"]:
                np.copyto(st.force[: st.n], arrays["force"])
                np.copyto(st.torque[: st.n], arrays["torque"])
                self._force_version = system.version
            if d["spring_valid"]:
                self._spring_version = self._spring_key(system)

    def reset(self) -> None:
        """Start afresh (first trial step the system's default dt, start force and spring
        rate recomputed), counters kept: after restoring a checkpoint of another scheme."""
        self.invalidate()
        self._n = -1
        self.dt = None

    def diagnostics(self) -> dict[str, float]:
        """Monitor columns: adaptive_dt [s] (next trial step), last_error [-], accepted,
        rejected, forced steps, integrator force evaluations, evaluations per accepted step."""
        return {"adaptive_dt": self.dt if self.dt is not None else math.nan,
                "adaptive_last_dt": self.last_dt,
                "adaptive_error": self.last_error, "steps_accepted": self.accepted,
                "steps_rejected": self.rejected, "steps_forced": self.forced,
                "integrator_force_evaluations": self.force_evaluations,
                "onset_landings": self.onset_landings,
                "evaluations_per_step": self.force_evaluations / max(self.accepted, 1)}
