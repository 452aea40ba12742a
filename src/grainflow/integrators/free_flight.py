"""Contact-aware fixed stepping (``scheme = "euler-free"``, issue 14): MFiX's symplectic Euler
at the fixed step dt (t_c / tcoll_ratio) while any contact is active or can start within the
next two steps, and one exact free-flight step otherwise.

While nothing touches, every particle feels gravity alone, so its motion is known in closed form,
x(t) = x + v t + g t^2 / 2 (:func:`~grainflow.kernels.update_body.ballistic_update`), and the
earliest moment any listed pair or plane wall can start to touch is a root of a quadratic
(:mod:`grainflow.kernels.onset_body`). The scheme then replaces the k Euler steps that would
carry the system up to that moment by one exact step of k dt, with

    k = floor(min(t_onset, t_skin, t_hook) / dt),   taken when k >= 2,

t_onset the earliest predicted onset (listed pairs and analytic plane walls within reach),
t_skin the time in which the fastest particle could leave the neighbour list's skin (so the
list stays valid: |x - x_ref| <= skin / 2), and t_hook the time until a hook must act or
the run lands (``system.step_horizon``; the fixed step that follows then ends where a
fixed-step run would call the hook: output and checkpoints see the same times). The step
stays on the fixed-step grid t_0 + m dt, so a contact starts at the same phase within a step
as with fixed Euler, and inside contacts the solution is MFiX's own.

When a free-flight step is possible: the last force evaluation found no contact at all (pair
or wall: then every tangential spring is zero, so nothing needs to be committed for them), no
fluid force acts (its force depends on v and is not constant), no mesh wall is present (its
onsets are not predicted), no wall moves, and every hook has a trigger known in advance (a
hook that must see every step, such as a particle source, rules free-flight steps out). A
free-flight step counts as one step of ``step_count`` and as no force evaluation.

When the skin alone stops a free-flight step, the scheme rebuilds the neighbour list at the
present positions (no particle data changes) with a skin wide enough for the flight (at most
:data:`FREE_SKIN_DIAMETERS` diameters) and predicts again, so free flight is not broken into
short pieces; when contacts resume the list is rebuilt with its own skin if the wide one holds
many more pairs, else it keeps the wide skin until its own rebuild. The flights and the fixed
steps of the contacts between them run in one call of the run loop: the compiled loop
(:func:`~grainflow.backends.cpu.launchers.euler_free_steps`) takes a fixed step or, after a
step without contact, scans and flies, by the rule of :meth:`EulerFreeIntegrator.
free_steps_possible`; it returns to Python where a flight needs a wider list, where a wide list
must be given back before a contact, where a hook is due, at the landing time and at the
Simulation's other stops. The first step of a run, or after an edit of the state, asks the
state whether anything touches (where a spring is non-zero, resetting the springs of what does
not touch, as an evaluation would) instead of taking a fixed step.

The counters (``fine_steps``, ``free_steps``, ``free_steps_skipped``: the fixed steps the
free-flight steps replaced, ``scans``, ``rebuilds``: those of the scheme) are in
:meth:`diagnostics` and the checkpoint, with the flag that says whether the last evaluation was
contact-free (or that it is unknown), so a restart continues bitwise.
"""

from __future__ import annotations

import math

import numpy as np

from ..forces.walls import runs_can_move
from ..kernels.onset_body import skin_time
from .base import StepResult
from .euler import EulerIntegrator

SKIN_MARGIN = 0.999
"""Fraction of the skin budget (skin / 2 minus the displacement since the build) that a
free-flight step may use: round-off in the bound must not let a particle leave the skin."""
ONSET_MARGIN = 1.0 - 1e-9
"""Factor on the predicted onset time: a free-flight step ends before the contact starts even
with the rounding of the root."""
FREE_SKIN_DIAMETERS = 2.0
"""Largest neighbour skin of a free flight, in largest diameters: with the default skin (0.1
diameter) a free-flight step is cut at every twentieth of a diameter of travel, each cut a
rebuild and a scan; the wider list exists only between contacts (restored at the next fixed
step)."""
MIN_FREE_STEPS = 2
"""Fewest fixed steps a free-flight step must replace (one would cost as much as the step)."""


def free_flight_allowed(system, terms, fluid: bool = False, moving_planes: bool = False,
                        static_meshes: bool = False) -> bool:
    """Whether the free-flight prediction holds for ``system``: no mesh wall (its onsets are
    not predicted) unless ``static_meshes`` and none moves (a scheme that measures each
    particle's gap to the meshes: the multirate scheme), no fluid force unless ``fluid`` (a
    scheme that flies under the frozen fluid force exactly and widens its predictions by
    the fluid's deviation: the multirate scheme), and no wall that moves or will move unless ``moving_planes`` and every such
    wall is a plane (its onset is predicted at its constant velocity, and a scheme's
    sub-steps move it: the multirate scheme; a moving surface of revolution needs its rim
    joints re-marked from Python every step). Shared by the free-flight, multirate and
    adaptive schemes."""
    if system.meshes and not (static_meshes
                              and not any(any(m.velocity) for m in system.meshes)):
        return False
    if not fluid and any(getattr(t, "name", "") == "fluid" for t in terms):
        return False
    if moving_planes:
        return runs_can_move(system.walls)
    if system.walls_moving:
        return False
    return not any(any(getattr(w, "velocity", (0.0,))) for w in system.walls)


def capped_skin(system, want: float) -> float:
    """A wider neighbour skin [m] for free flight: ``want``, at most FREE_SKIN_DIAMETERS
    largest diameters and what the periodic box admits (box >= 2 cutoff, with room)."""
    st = system.state
    d_max = 2.0 * float(st.radius[: st.n].max())
    want = min(want, FREE_SKIN_DIAMETERS * d_max)
    dom = system.domain
    periodic = [float(length) for length, p in zip(dom.length, dom.periodic_array) if p]
    if periodic:
        want = min(want, 0.45 * min(periodic) - d_max)
    return want


class EulerFreeIntegrator(EulerIntegrator):
    """Symplectic Euler at a fixed dt inside contacts, exact free flight between them (module
    docstring). ``dt`` [s]: the fixed step (default the system's, t_c / tcoll_ratio)."""

    name = "euler-free"

    def __init__(self, dt: float | None = None):
        super().__init__(dt)
        self.fine_steps = 0
        self.free_steps = 0
        self.free_steps_skipped = 0
        self.scans = 0
        self.rebuilds = 0
        self._base_skin = None
        """The list's skin before a free flight first widened it [m] (None: never widened)."""
        self._base_pairs = 0
        self._widened = False
        self._contact_free = None
        """Whether the last force evaluation found no contact (every spring is then zero);
        None: unknown (a new run, an edited state: the state is asked)."""

    # -- when a free-flight step may be taken ----------------------------------------------------
    def free_steps_possible(self, system, backend, terms, step: float,
                            remaining: float = math.inf) -> int:
        """How many fixed steps of ``step`` [s] one free-flight step may replace now (0:
        take a fixed step), ending before ``system.step_horizon`` and a landing time
        ``remaining`` [s] ahead."""
        if not free_flight_allowed(system, terms):
            return 0
        horizon = system.step_horizon
        if not horizon > step:
            return 0
        nl = system.neighbors
        if system.state.n == 0 or not (nl.valid and nl.x_ref.shape[0] == system.state.n):
            return 0
        if self._contact_free is None and not self._springs_all_zero(system):
            self._establish_contact_free(system, backend, terms)
        if self._contact_free is False:
            return 0
        gmag = float(np.linalg.norm(system.gravity))
        full = step * (1.0 + 1e-9)
        for attempt in range(2):
            touching, onset, vmax, disp = backend.free_flight_scan(system, terms)
            self.scans += 1
            if self._contact_free is None:
                # every spring is zero (a new run): the scan tells whether anything touches
                self._contact_free = touching == 0
            if touching or not onset > MIN_FREE_STEPS * step:
                return 0
            # the hook or landing time is not passed (the fixed step after the free-flight
            # step ends where a fixed-step run would call the hook, or lands)
            other = min(onset * ONSET_MARGIN, horizon, remaining)
            if not other > MIN_FREE_STEPS * full:
                return 0
            t_skin = skin_time(SKIN_MARGIN * (0.5 * nl.skin - disp), vmax, gmag)
            limit = min(other, t_skin)
            k = int(limit / full) if math.isfinite(limit) else 1 << 40
            if attempt == 0 and t_skin < other:
                # the skin stops the flight before anything else would: rebuild the list at
                # the present positions (no particle data changes) with a skin that covers
                # the flight up to the other limits (at most FREE_SKIN_DIAMETERS diameters),
                # and predict again, where that is wider or the skin is used up (rather than
                # fly to the skin's end and rebuild then: one call of the run loop less per
                # flight)
                wide = self._free_skin(system, other, vmax, gmag)
                if wide > nl.skin or k < MIN_FREE_STEPS:
                    self._note_widening(system)
                    backend.rebuild(system, skin=wide)
                    self.rebuilds += 1
                    continue
            if k >= MIN_FREE_STEPS:
                return k
            return 0
        return 0

    @staticmethod
    def _springs_all_zero(system) -> bool:
        """Whether every pair and wall spring is zero (a new run, or one whose springs were
        all reset): then whether anything touches is all a flight needs to know."""
        return not (system.neighbors.history.any()
                    or system.state.arrays["wall_history"].any())

    def _establish_contact_free(self, system, backend, terms) -> bool:
        """Whether nothing touches now, where no force evaluation has told it (a new run, an
        edited state): the springs of every pair and plane that does not touch are reset, as
        the next evaluation would (:meth:`CpuBackend.mark_active` with no horizon and no
        gap marks only what touches), so with none touching every spring is zero and a
        free-flight step may start without a fixed step first."""
        touching = backend.mark_active(system, terms, 0.0, 0.0)
        self._contact_free = not touching.any()
        return self._contact_free

    def _free_skin(self, system, span: float, vmax: float, gmag: float) -> float:
        """Skin [m] for a free flight of ``span`` [s]: twice the farthest a particle can
        move in it, at least the list's present skin, at most FREE_SKIN_DIAMETERS largest
        diameters and what the periodic box admits (box >= 2 cutoff); the list's skin before
        the first enlargement is remembered and restored when contacts resume."""
        nl = system.neighbors
        base = nl.skin if self._base_skin is None else self._base_skin
        reach = vmax * span + 0.5 * gmag * span * span if math.isfinite(span) else math.inf
        return max(nl.skin, base, capped_skin(system, 2.0 * reach / SKIN_MARGIN))

    def _note_widening(self, system) -> None:
        """Before a rebuild with a free flight's skin: remember the list's own skin (the
        widest a list may keep once contacts resume) and its pair count."""
        nl = system.neighbors
        if self._base_skin is None:
            self._base_skin = nl.skin
        if not self._widened:
            self._base_pairs = nl.n_pairs
            self._widened = True

    def _restore_skin(self, system, backend) -> None:
        """Back to the list's own skin once contacts resume, where the wide list holds many
        more pairs (they cost pair-pass time in contact): more than twice the pairs of the
        list at its own skin, plus one per particle."""
        if not self._widened:
            return
        nl = system.neighbors
        if nl.n_pairs > 2 * self._base_pairs + system.state.n:
            backend.rebuild(system, skin=self._base_skin)
            self.rebuilds += 1
        # else the wide list stays until its own skin asks for a rebuild (valid all along;
        # the Simulation's rebuild then uses the run's skin)
        self._widened = False

    def _free_step(self, system, backend, terms, step: float, k: int) -> StepResult:
        """One exact free-flight step of k fixed steps, written in place (the springs are all
        zero and stay so)."""
        kin = backend.kinematics(system)
        loads = backend.loads(system)
        scan = backend.ballistic_step(system, terms, k * step, kin, loads)
        self.free_steps += 1
        self.free_steps_skipped += k
        self._contact_free = True
        return StepResult(k * step, kin, loads, backend.empty_stats(), float(scan[0]),
                          bool(scan[1] > 0), bool(scan[2] > 0), force_evaluations=0,
                          extra={"free_steps": k}, in_place=True)

    def _note_contacts(self, backend, stats) -> None:
        self._contact_free = backend.contact_count(stats) == 0

    # -- protocol --------------------------------------------------------------------------------
    def advance(self, system, backend, terms, dt_limit: float | None = None,
                dt: float | None = None) -> StepResult:
        step = float(dt) if dt is not None else self.next_dt(system)
        if dt_limit is None and dt is None:
            k = self.free_steps_possible(system, backend, terms, step)
            if k:
                return self._free_step(system, backend, terms, step, k)
        if self._widened:
            self._restore_skin(system, backend)
        result = super().advance(system, backend, terms, dt_limit=dt_limit, dt=dt)
        self.fine_steps += 1
        self._note_contacts(backend, result.stats)
        return result

    def advance_steps(self, system, backend, terms, k_max: int, t: float, t_stop: float,
                      t_end: float, eps_end: float, disp2_limit: float, overlap_limit: float,
                      dt: float | None = None) -> StepResult:
        """Up to ``k_max`` steps in one backend call: fixed steps in contacts and the free
        flights between them in one compiled loop (:meth:`CpuBackend.euler_free_steps`, the
        rule of :meth:`free_steps_possible`), which stops where the skin alone would stop a
        flight (the next call widens the list) or where the Simulation must act. Before it,
        :meth:`free_steps_possible` asks the state whether anything touches (when unknown)
        and widens a list that its skin would stop; a wide list is given back at the end of
        flights where it holds many more pairs (:meth:`_restore_skin`). Where no flight is
        allowed (a mesh, a moving wall, a fluid, an explicit ``dt``), fixed steps only."""
        step = float(dt) if dt is not None else self.next_dt(system)
        if dt is not None or not free_flight_allowed(system, terms):
            if self._widened:
                self._restore_skin(system, backend)
            k, t_new, stats, scan = backend.euler_steps(
                system, terms, step, k_max, t, t_stop, t_end, eps_end,
                min(disp2_limit, (0.5 * system.neighbors.skin) ** 2), overlap_limit,
                land=True)
            self.fine_steps += k
            self._note_contacts(backend, stats)
            return StepResult(step, backend.kinematics(system), backend.loads(system), stats,
                              float(scan[0]), bool(scan[1] > 0), bool(scan[2] > 0),
                              force_evaluations=k, steps=k, end_time=t_new, in_place=True,
                              walls_moved=True)
        flies = self.free_steps_possible(system, backend, terms, step, t_end - t - eps_end)
        if not flies and self._widened:
            self._restore_skin(system, backend)
        nl = system.neighbors
        n = system.state.n
        # a wide list that holds many more pairs ends the call after a flight, so that the
        # contact that follows runs on the list's own skin (restored by the next call)
        restore_due = self._widened and nl.n_pairs > 2 * self._base_pairs + n
        # the list may have been rebuilt (wider or narrower) above: the displacement bound
        # is that of the list the loop runs on ((skin / 2)^2, what the Simulation passes for
        # an unchanged list)
        k, t_new, stats, scan, counts = backend.euler_free_steps(
            system, terms, step, k_max, t, t_stop, t_end, eps_end, (0.5 * nl.skin) ** 2,
            overlap_limit, skin_margin=SKIN_MARGIN, onset_margin=ONSET_MARGIN,
            min_steps=MIN_FREE_STEPS, contact_free=self._contact_free is True,
            widest=capped_skin(system, math.inf), stop_after=restore_due, land=True)
        fixed, replaced = counts["fixed"], counts["replaced"]
        self.fine_steps += fixed
        self.free_steps += counts["flights"]
        self.free_steps_skipped += replaced
        self.scans += counts["scans"]
        self._note_contacts(backend, stats)
        return StepResult(step, backend.kinematics(system), backend.loads(system), stats,
                          float(scan[0]), bool(scan[1] > 0), bool(scan[2] > 0),
                          force_evaluations=fixed, steps=k, end_time=t_new, in_place=True,
                          extra={"free_steps": replaced})

    def invalidate(self) -> None:
        """After an edit of the state: whether anything touches is asked of the state before
        the next free-flight step."""
        self._contact_free = None

    def reset(self) -> None:
        self.invalidate()

    def state_dict(self, system=None) -> dict:
        return {"scheme": self.name, "fine_steps": self.fine_steps,
                "free_steps": self.free_steps, "free_steps_skipped": self.free_steps_skipped,
                "scans": self.scans, "rebuilds": self.rebuilds,
                "contact_free": -1 if self._contact_free is None else int(self._contact_free),
                "base_skin": math.nan if self._base_skin is None else self._base_skin,
                "base_pairs": self._base_pairs, "widened": self._widened}

    def check_state_dict(self, d: dict, system) -> str | None:
        if d.get("scheme") != self.name:
            return f"integrator state of scheme {d.get('scheme')!r}, expected {self.name!r}"
        missing = [k for k in ("fine_steps", "free_steps", "free_steps_skipped", "scans",
                               "rebuilds", "contact_free") if k not in d]
        return f"integrator values {missing} missing" if missing else None

    def load_state_dict(self, d: dict, system, backend=None) -> None:
        why = self.check_state_dict(d, system)
        if why is not None:
            raise ValueError(why)
        for k in ("fine_steps", "free_steps", "free_steps_skipped", "scans", "rebuilds"):
            setattr(self, k, int(d[k]))
        flag = int(d["contact_free"])            # -1 unknown, 0 in contact, 1 free
        self._contact_free = None if flag < 0 else bool(flag)
        base = float(d.get("base_skin", math.nan))
        self._base_skin = base if math.isfinite(base) else None
        self._base_pairs = int(d.get("base_pairs", 0))
        self._widened = bool(d.get("widened", False))

    def diagnostics(self) -> dict:
        """Monitor columns: fixed steps, free-flight steps, the fixed steps they replaced, and
        the fraction of simulated fixed steps that were free flight."""
        total = self.fine_steps + self.free_steps_skipped
        return {"fine_steps": self.fine_steps, "free_steps": self.free_steps,
                "free_steps_skipped": self.free_steps_skipped,
                "free_fraction": self.free_steps_skipped / total if total else 0.0}
