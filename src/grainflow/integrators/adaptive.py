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

Nothing is committed before a step is accepted: the predictor and corrector write to the
integrator's own arrays, the corrector's springs go to ``sim.neighbors.history_next`` and the
simulation's wall-spring scratch, and only on acceptance are x, v, w, the force, the springs
(``sim.commit_springs()``), the walls, time and step counter updated. A rejected try leaves the
committed state bitwise unchanged (tests/unit/test_adaptive.py).

Which spring the corrector uses. The tangential spring xi obeys d xi / dt = v_t (projected on
the tangent plane, Coulomb-capped in :mod:`grainflow.physics.spring_dashpot`), so it is part of
the state that the Heun pair integrates. ``compute_forces(s, ...)`` reads an input spring H,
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
step and whenever the state was changed from outside (particles added, removed or permuted,
``Simulation.step`` called directly, :meth:`AdaptiveIntegrator.invalidate`).

Neighbour list. The predictor is fused with the displacement scan: if a trial x* has moved
more than skin / 2 from the list's reference positions, the list is rebuilt at the committed
x^n (which changes no particle data) and the predictor redone; if even then x* is beyond
skin / 2 the step is halved. dt_max also keeps every particle's free flight within
``skin_fraction`` of the skin per step.

Limits. dt_max = min(t_c / ``dt_max_tcoll``, ``skin_fraction`` skin / v_max) [s] (the first
stops a step from jumping over a whole contact: at dt <= t_c / 5 a pair moves less than the
largest overlap of its collision), dt_min = t_c / ``dt_min_tcoll`` [s], t_c the shortest
collision time of the pairs present (``Simulation.collision_times``).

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
from numba import prange

from ..jit import body, cpu_launcher
from ..kernels.cpu_forces import MAX_OVERLAP_RATIO, STAT_ENERGY, STAT_MAX_OVERLAP, STAT_WALL_CONTACTS
from ..kernels.particle_body import store_total_force
from .controller import StepController
from .symplectic_euler import scan_particle

NORMS = ("absolute", "relative")
DEFAULT_TOLERANCE = 3.0e-4
"""Default ``tol`` [-]: the largest round tolerance at which every engine validation case
passes with this scheme (docs/adaptive.md; at 1e-3 the 5 deg oblique impact misses)."""

# columns of the corrector's per-chunk scan
C_ERR, C_VMAX2, C_VSUM2, C_DISP2, C_BAD, C_OUT, C_OVERLAP = range(7)


@body
def heun_predict_particle(i, x, v, omega, force, torque, mass, inertia, dt, xs, vs, ws):
    """Euler predictor for particle i: v* = v + (F/m) dt, x* = x + v* dt, w* = w + (T/I) dt."""
    inv_m = 1.0 / mass[i]
    inv_i = 1.0 / inertia[i]
    for a in range(3):
        vs[i, a] = v[i, a] + force[i, a] * inv_m * dt
        xs[i, a] = x[i, a] + vs[i, a] * dt
        ws[i, a] = omega[i, a] + torque[i, a] * inv_i * dt


@body
def heun_correct_particle(i, x, v, omega, force, torque, force_s, torque_s, mass, inertia,
                          radius, dt, vs, ws, xn, vn, wn):
    """Trapezoidal corrector for particle i; returns (error [m/s], |v^{n+1}|^2 [m^2/s^2]).

    v' = v + (F + F*) dt / (2 m), x' = x + (v + v') dt / 2, w' = w + (T + T*) dt / (2 I);
    error = max(|v' - v*|, R |w' - w*|)."""
    h = 0.5 * dt
    inv_m = 1.0 / mass[i]
    inv_i = 1.0 / inertia[i]
    dv2 = 0.0
    dw2 = 0.0
    v2 = 0.0
    for a in range(3):
        vn[i, a] = v[i, a] + (force[i, a] + force_s[i, a]) * inv_m * h
        xn[i, a] = x[i, a] + (v[i, a] + vn[i, a]) * h
        wn[i, a] = omega[i, a] + (torque[i, a] + torque_s[i, a]) * inv_i * h
        d = vn[i, a] - vs[i, a]
        dv2 += d * d
        d = wn[i, a] - ws[i, a]
        dw2 += d * d
        v2 += vn[i, a] * vn[i, a]
    err = math.sqrt(max(dv2, radius[i] * radius[i] * dw2))
    return err, v2


@cpu_launcher
def predict_and_extrapolate(n, nchunks, x, v, omega, force, torque, mass, inertia, dt, xs, vs,
                            ws, x_ref, count, hist, hist_prev, hist_out, wall_hist,
                            wall_hist_prev, wall_hist_out, c):
    """The predictor (:func:`heun_predict_particle`) fused with the corrector's input springs,
    in one pass over the particles.

    Springs: out = hist + c (hist - prev) over the used pair slots k < count[i] and every wall
    slot of particle i [m]: the spring half-advanced with the previous step's rate
    (c = dt / (2 s_prev), module docstring); c = 0 copies. Returns the largest squared
    displacement of x* from the neighbour list's reference positions ``x_ref`` over all
    particles [m^2] (inf: non-finite)."""
    out = np.zeros(nchunks)
    step = (n + nchunks - 1) // nchunks
    nw = wall_hist.shape[1]
    for ch in prange(nchunks):
        worst = 0.0
        for i in range(ch * step, min(n, (ch + 1) * step)):
            heun_predict_particle(i, x, v, omega, force, torque, mass, inertia, dt, xs, vs, ws)
            d2 = 0.0
            for a in range(3):
                d = xs[i, a] - x_ref[i, a]
                d2 += d * d
            if not d2 < np.inf:
                d2 = np.inf
            if d2 > worst:
                worst = d2
            for k in range(count[i]):
                for a in range(3):
                    h = hist[i, k, a]
                    hist_out[i, k, a] = h + c * (h - hist_prev[i, k, a])
            for w in range(nw):
                for a in range(3):
                    h = wall_hist[i, w, a]
                    wall_hist_out[i, w, a] = h + c * (h - wall_hist_prev[i, w, a])
        out[ch] = worst
    return out.max()


@cpu_launcher
def forces_heun_and_scan(n, nchunks, xs, vs, ws, radius, mass, inertia, ptype, wall_table,
                         model, walls, wall_hist_in, wall_hist_out, gravity, s, pair_buffer,
                         force_s, torque_s, stats, x, v, omega, force, torque, dt, xn, vn, wn,
                         x_ref, box_lo, box_hi, periodic):
    """The particle pass of the corrector's force evaluation at (x*, v*, w*) (:func:`total_force`
    with spring step ``s`` into ``force_s`` / ``torque_s``, wall statistics into ``stats``)
    fused with the trapezoidal corrector (:func:`heun_correct_particle`, step ``dt``) and the
    post-step scan, in one parallel region (as the fixed scheme's ``forces_euler_and_scan``).

    Returns a length-7 array reduced over the chunks (indices ``C_*``): largest error [m/s]
    (inf if non-finite), largest |v'|^2, sum of |v'|^2 [m^2/s^2], largest squared displacement
    from the list reference [m^2], 1 if a value is non-finite, 1 if a particle is outside a
    non-periodic extent (else 0), largest overlap / diameter of the evaluation."""
    out = np.zeros((nchunks, 6))
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        wall_contacts = 0
        max_ratio = 0.0
        energy = 0.0
        emax = 0.0
        vmax2 = 0.0
        vsum2 = 0.0
        dmax2 = 0.0
        first_bad = -1
        first_out = -1
        for i in range(c * step, min(n, (c + 1) * step)):
            nw, ratio, e = store_total_force(i, xs, vs, ws, radius, mass, ptype, wall_table,
                                             model, walls, wall_hist_in, wall_hist_out,
                                             gravity, s, pair_buffer, force_s, torque_s)
            wall_contacts += nw
            if ratio > max_ratio:
                max_ratio = ratio
            energy += e
            err, v2 = heun_correct_particle(i, x, v, omega, force, torque, force_s, torque_s,
                                            mass, inertia, radius, dt, vs, ws, xn, vn, wn)
            d2, bad, outside = scan_particle(i, xn, vn, x_ref, box_lo, box_hi, periodic)
            if outside and first_out < 0:
                first_out = i
            if bad or not (err < np.inf and v2 < np.inf):
                err = np.inf
                d2 = np.inf
                if first_bad < 0:
                    first_bad = i
            emax = max(emax, err)
            vmax2 = max(vmax2, v2)
            vsum2 += v2
            dmax2 = max(dmax2, d2)
        stats[c, STAT_WALL_CONTACTS] = wall_contacts
        if max_ratio > stats[c, STAT_MAX_OVERLAP]:
            stats[c, STAT_MAX_OVERLAP] = max_ratio
        stats[c, STAT_ENERGY] += energy
        out[c, C_ERR] = emax
        out[c, C_VMAX2] = vmax2
        out[c, C_VSUM2] = vsum2
        out[c, C_DISP2] = dmax2
        out[c, C_BAD] = first_bad
        out[c, C_OUT] = first_out
    red = np.zeros(7)
    for c in range(nchunks):
        red[C_ERR] = max(red[C_ERR], out[c, C_ERR])
        red[C_VMAX2] = max(red[C_VMAX2], out[c, C_VMAX2])
        red[C_VSUM2] += out[c, C_VSUM2]
        red[C_DISP2] = max(red[C_DISP2], out[c, C_DISP2])
        if out[c, C_BAD] >= 0:
            red[C_BAD] = 1.0
        if out[c, C_OUT] >= 0:
            red[C_OUT] = 1.0
        red[C_OVERLAP] = max(red[C_OVERLAP], stats[c, STAT_MAX_OVERLAP])
    return red


class AdaptiveIntegrator:
    """Embedded symplectic-Euler / trapezoidal (Heun) integrator with step-size control.

    ``AdaptiveIntegrator(sim, tol=3e-4)`` then ``.step()`` or ``.run(time=... [s])``.

    Parameters: ``sim`` (:class:`~grainflow.simulation.Simulation`), ``tol`` [-] (target of the
    dimensionless error estimate, default :data:`DEFAULT_TOLERANCE` = 3e-4: a velocity
    error per step of 0.03 % of the velocity scale), ``controller`` (a :class:`StepController`; default one with ``tol``),
    ``norm`` ("absolute" | "relative", see the module docstring), ``velocity_scale`` U [m/s],
    ``dt`` [s] (first trial step; default ``sim.dt``, i.e. t_c / tcoll_ratio), ``adaptive``
    (False: fixed dt, every step accepted, for order studies), ``dt_min`` / ``dt_max`` [s]
    (override the defaults t_c / ``dt_min_tcoll`` and min(t_c / ``dt_max_tcoll``,
    ``skin_fraction`` skin / v_max)), ``reuse_force`` (default True), ``spring_order`` (2:
    trapezoidal spring, 1: backward-Euler spring).

    Counters (also in :meth:`diagnostics`): ``accepted``, ``rejected``, ``forced`` (accepted at
    dt_min above the tolerance), ``force_evaluations`` (by this integrator; the simulation's
    ``force_evaluations`` counts all), ``skin_rebuilds`` (list rebuilds forced by a trial state),
    ``last_error`` [-], ``last_dt`` [s] (last accepted step), ``dt`` [s] (next trial step).

    Reference: the scheme of DESIGN.md idea 1; Heun's method (Hairer et al., *Solving ODEs I*,
    II.1 and II.4).
    """

    def __init__(self, sim, tol: float = DEFAULT_TOLERANCE, controller: StepController | None = None,
                 norm: str = "absolute", velocity_scale: float | None = None,
                 dt: float | None = None, adaptive: bool = True, dt_min: float | None = None,
                 dt_max: float | None = None, dt_min_tcoll: float = 1.0e4,
                 dt_max_tcoll: float = 5.0, skin_fraction: float = 0.25,
                 reuse_force: bool = True, spring_order: int = 2):
        if getattr(sim, "meshes", None):
            raise ValueError("scheme 'adaptive' does not support triangle-mesh walls yet (their "
                             "keyed contact slots are not extrapolated by the corrector); use "
                             "scheme 'euler', or analytic walls (plane, cylinder, cone, disk)")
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
        self.sim = sim
        self.controller = controller if controller is not None else StepController(tol=tol)
        if not adaptive:
            self.controller.enabled = False
        self.norm = norm
        self.reuse_force = bool(reuse_force)
        self.spring_order = int(spring_order)
        self.skin_fraction = float(skin_fraction)
        self.user_dt_min, self.user_dt_max = dt_min, dt_max
        self.dt_min_tcoll, self.dt_max_tcoll = float(dt_min_tcoll), float(dt_max_tcoll)
        self.user_velocity_scale = velocity_scale
        self._velocity_scale: float | None = velocity_scale
        self.dt = float(dt) if dt is not None else None
        """Next trial step [s]; None until the first step (then ``sim.dt``)."""
        self.accepted = 0
        self.rejected = 0
        self.forced = 0
        self.force_evaluations = 0
        self.skin_rebuilds = 0
        self.last_error = math.nan
        self.last_dt = math.nan
        self._tc: float | None = None
        self._vmax = math.nan
        self._vrms = math.nan
        self._list_valid = False
        self._force_key = None        # what the stored start force belongs to
        self._spring_key = None       # what the stored spring rate belongs to
        self._s_prev = 0.0
        self._alloc()

    # -- bookkeeping ---------------------------------------------------------------------------
    def _alloc(self) -> None:
        st, sim = self.sim.state, self.sim
        n, nw = st.n, len(sim.walls)
        self.xs, self.vs, self.ws = (np.zeros((n, 3)) for _ in range(3))
        self.xn, self.vn, self.wn = (np.zeros((n, 3)) for _ in range(3))
        self.fs, self.ts = np.zeros((n, 3)), np.zeros((n, 3))
        self.wh_in, self.wh_prev = np.zeros((n, nw, 3)), np.zeros((n, nw, 3))
        self._alloc_pairs()

    def _alloc_pairs(self) -> None:
        shape = self.sim.neighbors.history.shape
        self.h_in, self.h_prev = np.zeros(shape), np.zeros(shape)
        self._scratch_h = np.zeros(shape)
        self._spring_key = None

    def _state_key(self):
        """Identity of the committed state as this integrator last left it (a neighbour-list
        rebuild does not change it: forces do not depend on the list while it is valid)."""
        st, sim = self.sim.state, self.sim
        return (st.n, id(st.arrays["x"]), id(st.arrays["v"]), id(st.arrays["force"]),
                sim.step_count, sim.time)

    def _spring_state_key(self):
        """As :meth:`_state_key`, plus the list's build count (a rebuild moves the slots)."""
        return self._state_key() + (self.sim.neighbors.rebuilds,
                                    id(self.sim.neighbors.history))

    def invalidate(self) -> None:
        """Forget the stored start force and spring rate (call after editing the state)."""
        self._force_key = None
        self._spring_key = None
        self._list_valid = False

    def collision_time(self) -> float:
        """Shortest collision time t_c [s] of the pairs present (cached)."""
        if self._tc is None:
            self._tc = float(min(self.sim.collision_times().values()))
        return self._tc

    @property
    def dt_min(self) -> float:
        """Smallest step [s]: the user's, else t_c / dt_min_tcoll."""
        return self.user_dt_min if self.user_dt_min is not None else \
            self.collision_time() / self.dt_min_tcoll

    def dt_max_now(self) -> float:
        """Largest step [s] at the present state: the user's dt_max, else
        min(t_c / dt_max_tcoll, skin_fraction skin / v_max)."""
        if self.user_dt_max is not None:
            return self.user_dt_max
        cap = self.collision_time() / self.dt_max_tcoll
        if math.isfinite(self._vmax) and self._vmax > 0:
            cap = min(cap, self.skin_fraction * self.sim.neighbors.skin / self._vmax)
        return max(cap, self.dt_min)

    @property
    def velocity_scale(self) -> float:
        """U [m/s] of the norm: the user's, else (fixed at the first step) the largest particle
        speed, at least sqrt(2 |g| r_max) and 1e-6 m/s."""
        if self._velocity_scale is None:
            st, sim = self.sim.state, self.sim
            vmax = float(np.sqrt((st.v ** 2).sum(1)).max()) if st.n else 0.0
            g = float(np.linalg.norm(sim.gravity))
            r = float(st.radius.max()) if st.n else 0.0
            self._velocity_scale = max(vmax, math.sqrt(2.0 * g * r), 1e-6)
        return self._velocity_scale

    def _scale(self) -> float:
        if self.norm == "relative" and math.isfinite(self._vrms):
            return max(self._vrms, 1e-3 * self.velocity_scale)
        return self.velocity_scale

    # -- force evaluation with an explicit input spring ------------------------------------------
    def _evaluate(self, s, x, v, w, force, torque, h_in, wh_in, h_out, wh_out):
        """``sim.compute_forces(s, ...)`` reading the springs ``h_in`` / ``wh_in`` (None: the
        committed ones) and writing the advanced ones to ``h_out`` / ``wh_out``; nothing
        committed changes."""
        stats = self.sim.compute_forces(s, x, v, w, force, torque, history_out=h_out,
                                        wall_history_out=wh_out, history_in=h_in,
                                        wall_history_in=wh_in)
        self.force_evaluations += 1
        return stats

    def _start_force(self) -> None:
        """a^n at the committed state with the committed springs (s = 0) into state.force."""
        st = self.sim.state
        self._evaluate(0.0, None, None, None, st.force, st.torque, None, None,
                       self._scratch_h, self.wh_in)
        self._update_speeds(st.v)

    def _update_speeds(self, v) -> None:
        v2 = (v * v).sum(1)
        self._vmax = float(np.sqrt(v2.max())) if v2.size else 0.0
        self._vrms = float(np.sqrt(v2.mean())) if v2.size else 0.0

    # -- the step ----------------------------------------------------------------------------------
    def prepare(self) -> None:
        """Make the committed state ready for a try: scratch sized, neighbour list valid at
        x^n, start force a^n current (reused or recomputed). Changes no particle data (a list
        rebuild only wraps periodic positions)."""
        sim = self.sim
        st = sim.state
        if st.n == 0:
            raise ValueError("AdaptiveIntegrator: no particles to step")
        if self.dt is None:
            self.dt = float(sim.dt)
        if st.n != self.xs.shape[0] or len(sim.walls) != self.wh_in.shape[1]:
            self._alloc()
            self.invalidate()
            self._tc = None
        if self._state_key() != self._force_key:
            self._list_valid = False
        sim.ensure_neighbors(known_valid=self._list_valid)
        self._list_valid = True
        if sim.neighbors.history.shape != self.h_in.shape:
            self._alloc_pairs()
        key = self._state_key()
        if key != self._force_key:
            self._start_force()
            self._force_key = key
        if self._spring_state_key() != self._spring_key or self.spring_order == 1:
            self._spring_key = None

    def _spring_step(self, dt: float) -> tuple[float, float]:
        """(c, s) of the corrector's input spring H = xi + c (xi - H_prev) advanced by s
        (module docstring): (dt / (2 s_prev), dt / 2) when the previous step's spring rate is
        known, else (0, dt)."""
        if self._spring_key is not None and self._s_prev > 0:
            return 0.5 * dt / self._s_prev, 0.5 * dt
        return 0.0, dt

    def _predict(self, dt: float, c: float) -> float:
        """Predictor and corrector input springs; returns the largest squared displacement of
        x* from the list's reference positions [m^2]."""
        sim = self.sim
        st, nl = sim.state, sim.neighbors
        return predict_and_extrapolate(
            st.n, sim.threads, st.x, st.v, st.omega, st.force, st.torque, st.mass, st.inertia,
            dt, self.xs, self.vs, self.ws, nl.x_ref, nl.count, nl.history, self.h_prev,
            self.h_in, st.wall_history, self.wh_prev, self.wh_in, c)

    def attempt(self, dt: float) -> tuple[bool, float]:
        """One try of a step of ``dt`` [s] from the committed state (call :meth:`prepare`
        first). Commits it if the controller accepts it; returns (accepted, error [-]).
        A try that is not accepted leaves every committed array bitwise unchanged."""
        sim = self.sim
        st = sim.state
        half_skin2 = (0.5 * sim.neighbors.skin) ** 2
        c, s = self._spring_step(dt)
        disp = self._predict(dt, c)
        if not disp <= half_skin2:
            # rebuild at the committed x^n (history carried by id), then predict again
            sim.neighbors.invalidate()
            sim.ensure_neighbors()
            self.skin_rebuilds += 1
            if sim.neighbors.history.shape != self.h_in.shape:
                self._alloc_pairs()
            self._spring_key = None
            c, s = self._spring_step(dt)
            disp = self._predict(dt, c)
            if not disp <= half_skin2 and np.isfinite(disp) and dt > self.dt_min:
                return False, math.inf      # a step longer than skin / 2: shrink it
        nl = sim.neighbors
        dom = sim.domain
        moving = sim.wall_rows[:, 6:9].any()
        if moving:                          # walls at t + dt for the corrector force
            wall_rows0 = sim.wall_rows.copy()
            sim.wall_rows[:, 0:3] += dt * wall_rows0[:, 6:9]
        try:
            stats = sim._pair_pass(s, self.xs, self.vs, self.ws, self.h_in, nl.history_next)
            scan = forces_heun_and_scan(
                st.n, sim.threads, self.xs, self.vs, self.ws, st.radius, st.mass, st.inertia,
                st.type, sim.pw_table, sim.contacts.model, sim.wall_rows, self.wh_in,
                sim._wall_history_next, sim.gravity, s, sim._pair_buffer, self.fs, self.ts,
                stats, st.x, st.v, st.omega, st.force, st.torque, dt, self.xn, self.vn,
                self.wn, nl.x_ref, dom.lo_array, dom.hi_array, dom.periodic_array)
        finally:
            if moving:
                sim.wall_rows[:] = wall_rows0
        sim._merge_mesh_stats(stats)
        sim.force_evaluations += 1
        self.force_evaluations += 1
        err = scan[C_ERR] / self._scale()
        if not self.controller.accept(dt, err, self.dt_min):
            return False, err
        if self.controller.enabled and err > self.controller.reject_factor * self.controller.tol:
            self.forced += 1
        self._commit(dt, stats, scan, s)
        return True, err

    def step(self, dt_limit: float | None = None) -> float:
        """One accepted step (with as many rejected tries as needed); returns its dt [s].
        ``dt_limit`` [s] caps this step only (e.g. to land on an output time)."""
        sim = self.sim
        sim._run_hooks("pre_force")
        sim.sync_wall_velocities()
        self.prepare()
        ctrl = self.controller
        dt = min(self.dt, self.dt_max_now())
        if dt_limit is not None:
            dt = min(dt, dt_limit)
        dt = max(dt, min(self.dt_min, dt_limit if dt_limit is not None else math.inf))
        while True:
            accepted, err = self.attempt(dt)
            if accepted:
                break
            self.rejected += 1
            dt = min(ctrl.propose(dt, err, self.dt_min, self.dt_max_now(), rejected=True),
                     0.5 * dt if not math.isfinite(err) else 0.9 * dt)
        self.last_error = err
        self.last_dt = dt
        if ctrl.enabled:
            self.dt = ctrl.propose(dt, err, self.dt_min, self.dt_max_now())
        elif dt_limit is None:
            self.dt = dt
        sim._run_hooks("post_step")
        return dt

    def _commit(self, dt, stats, scan, s) -> None:
        """Make the accepted try current. The new x, v, w (and, with force reuse, the corrector
        force) are swapped in, not copied: the integrator's arrays become scratch."""
        sim = self.sim
        st = sim.state
        arr = st.arrays
        arr["x"], self.xn = self.xn, arr["x"]
        arr["v"], self.vn = self.vn, arr["v"]
        arr["omega"], self.wn = self.wn, arr["omega"]
        sim.commit_springs()
        self.h_prev, self.h_in = self.h_in, self.h_prev
        self.wh_prev, self.wh_in = self.wh_in, self.wh_prev
        self._s_prev = s
        sim._advance_walls(dt)
        sim.time += dt
        sim.step_count += 1
        sim._last_stats = stats.copy()
        sim._last_dt = dt
        n = max(st.n, 1)
        self._vmax = math.sqrt(scan[C_VMAX2])
        self._vrms = math.sqrt(scan[C_VSUM2] / n)
        self._list_valid = bool(scan[C_DISP2] <= (0.5 * sim.neighbors.skin) ** 2)
        sim._list_still_valid = self._list_valid
        self.accepted += 1
        if self.reuse_force:
            arr["force"], self.fs = self.fs, arr["force"]
            arr["torque"], self.ts = self.ts, arr["torque"]
            self._force_key = self._state_key()
        else:
            self._force_key = None
        self._spring_key = self._spring_state_key()
        if scan[C_BAD] > 0 or scan[C_OUT] > 0 or scan[C_OVERLAP] > MAX_OVERLAP_RATIO:
            sim.check_state(stats)

    def run(self, time: float | None = None, steps: int | None = None) -> None:
        """Advance for a simulated ``time`` [s] (the last step lands on it) or ``steps`` steps."""
        if (time is None) == (steps is None):
            raise ValueError("run: give exactly one of time=... [s] or steps=...")
        if steps is not None:
            for _ in range(int(steps)):
                self.step()
            return
        if not time >= 0:
            raise ValueError(f"run: time must be >= 0 s, got {time}")
        end = self.sim.time + float(time)
        eps = 1e-12 * max(1.0, abs(end))
        while self.sim.time < end - eps:
            self.step_toward(end)

    def step_toward(self, end: float) -> float:
        """One accepted step towards the simulated time ``end`` [s] (> sim.time); the last one
        lands on it: a step that would overshoot is cut to the remaining time, and a remainder
        between 1 and 1.5 trial steps is split into two similar steps rather than leaving a
        tiny last one. Returns the step taken [s]."""
        if self.dt is None:
            self.dt = float(self.sim.dt)
        remaining = end - self.sim.time
        trial = self.dt
        limit = remaining if remaining < 1.5 * trial else None
        if limit is not None and remaining > trial:
            limit = 0.5 * remaining      # two similar steps rather than a tiny last one
        dt = self.step(dt_limit=limit)
        if limit is not None and (not self.controller.enabled
                                  or self.last_error <= self.controller.tol):
            self.dt = max(self.dt, trial)
        return dt

    # -- checkpoint ---------------------------------------------------------------------------------
    CHECKPOINT_ARRAYS = ("force", "torque", "h_prev", "wh_prev")

    def checkpoint_state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """(scalars, arrays) that let a restart continue this integrator bitwise: the next trial
        dt, counters, velocity scale, the previous spring step s_prev and whether the stored
        start force and spring rate are current; arrays: the start force and torque a^n
        (reused by the next step) and the previous input springs H_prev (pair slots of the
        checkpointed neighbour list, and wall slots). Written by
        :func:`grainflow.io.checkpoint.write_checkpoint` under ``/integrator``."""
        st = self.sim.state
        force_valid = self._force_key is not None and self._force_key == self._state_key()
        spring_valid = (self._spring_key is not None
                        and self._spring_key == self._spring_state_key()
                        and self.h_prev.shape == self.sim.neighbors.history.shape)
        scalars = {"scheme": "adaptive", "dt": self.dt, "accepted": self.accepted,
                   "rejected": self.rejected, "forced": self.forced,
                   "force_evaluations": self.force_evaluations,
                   "skin_rebuilds": self.skin_rebuilds, "last_error": self.last_error,
                   "last_dt": self.last_dt, "velocity_scale": self._velocity_scale,
                   "s_prev": self._s_prev, "vmax": self._vmax, "vrms": self._vrms,
                   "list_valid": bool(self._list_valid), "force_valid": bool(force_valid),
                   "spring_valid": bool(spring_valid)}
        arrays = {"force": st.force[: st.n], "torque": st.torque[: st.n],
                  "h_prev": self.h_prev, "wh_prev": self.wh_prev}
        return scalars, arrays

    def check_checkpoint_state(self, scalars: dict, arrays: dict, n: int,
                               history_shape: tuple) -> str | None:
        """Why ``(scalars, arrays)`` cannot be restored into a state of ``n`` particles whose
        neighbour history has ``history_shape``; None if it can."""
        if scalars.get("scheme") != "adaptive":
            return f"integrator state of scheme {scalars.get('scheme')!r}, expected 'adaptive'"
        missing = [k for k in self.CHECKPOINT_ARRAYS if k not in arrays]
        if missing:
            return f"integrator arrays {missing} missing"
        nw = len(self.sim.walls)
        want = {"force": (n, 3), "torque": (n, 3), "h_prev": tuple(history_shape),
                "wh_prev": (n, nw, 3)}
        for k, shape in want.items():
            if tuple(arrays[k].shape) != shape:
                return f"integrator array {k!r} has shape {tuple(arrays[k].shape)}, expected {shape}"
        return None

    def restore_checkpoint_state(self, scalars: dict, arrays: dict) -> None:
        """Inverse of :meth:`checkpoint_state`, called after the simulation state, neighbour
        list, time and step count are restored (checked by :meth:`check_checkpoint_state`)."""
        st = self.sim.state
        self._alloc()
        self._tc = None
        self.dt = scalars["dt"]
        for k in ("accepted", "rejected", "forced", "force_evaluations", "skin_rebuilds"):
            setattr(self, k, int(scalars[k]))
        self.last_error, self.last_dt = scalars["last_error"], scalars["last_dt"]
        if self.user_velocity_scale is None:
            self._velocity_scale = scalars["velocity_scale"]
        self._s_prev = scalars["s_prev"]
        self._vmax, self._vrms = scalars["vmax"], scalars["vrms"]
        self._list_valid = bool(scalars["list_valid"])
        np.copyto(self.h_prev, arrays["h_prev"])
        np.copyto(self.wh_prev, arrays["wh_prev"])
        if scalars["force_valid"]:
            np.copyto(st.force[: st.n], arrays["force"])
            np.copyto(st.torque[: st.n], arrays["torque"])
            self._force_key = self._state_key()
        else:
            self._force_key = None
        self._spring_key = self._spring_state_key() if scalars["spring_valid"] else None

    def restore_checkpoint_state_fresh(self) -> None:
        """After restoring a checkpoint that holds no integrator state: start afresh (first
        trial step ``sim.dt``, start force and spring rate recomputed), counters kept."""
        self._alloc()
        self.invalidate()
        self._tc = None
        self.dt = None

    def diagnostics(self) -> dict[str, float]:
        """Monitor columns: adaptive_dt [s] (next trial step), last_error [-], accepted,
        rejected, forced steps, integrator force evaluations, evaluations per accepted step."""
        return {"adaptive_dt": self.dt if self.dt is not None else math.nan, "adaptive_last_dt": self.last_dt,
                "adaptive_error": self.last_error, "steps_accepted": self.accepted,
                "steps_rejected": self.rejected, "steps_forced": self.forced,
                "integrator_force_evaluations": self.force_evaluations,
                "evaluations_per_step": self.force_evaluations / max(self.accepted, 1)}
