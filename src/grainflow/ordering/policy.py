"""When to reorder during a run: every N neighbour-list rebuilds (or steps), and ``auto``.

:func:`install` adds the hook that applies a :class:`ReorderPolicy` to a Simulation and
returns the :class:`Reorderer` that keeps the counts (reorders, reorder seconds, the
method ``auto`` chose). Two timings:

- ``when="before_rebuild"`` (default): a ``pre_force`` hook permutes at the start of a step
  in which the neighbour list is going to be rebuilt anyway (the previous step's scan found a
  displacement above skin/2, or the list is invalid), so the rebuild that follows is the one
  that uses the new order and the reordering costs no extra rebuild;
- ``when="after_rebuild"``: a ``post_step`` hook watching ``sim.neighbors.rebuilds`` permutes
  right after a rebuild happened (the order of the grid the list was just built on);
  :meth:`Simulation.permute` renumbers the valid list with the particles
  (:meth:`NeighborList.permute`), so this costs no extra rebuild either and the rebuild
  schedule is the unpermuted run's.

``auto`` (:mod:`.auto`) races the candidates: trial windows of ``trial_rebuilds`` rebuild
cycles, in rounds of alternating order, scored from the medians of the recorded step times;
from round ``trial_rounds`` on, a candidate is dropped once the leader is, with 97.5 %
confidence, not more than ``margin`` slower than it; at most ``max_trial_rounds`` rounds. The
race is run again when the particle distribution has changed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from .auto import AutoChooser
from .registry import ORDERINGS, ordering


@dataclass
class ReorderPolicy:
    """Which ordering, and how often. ``method``: a key of ``ORDERINGS`` or ``"auto"``;
    ``every_rebuilds`` [-] (reorder at every N-th neighbour rebuild) or ``every_steps`` [-]
    (at the first rebuild at least N steps after the last reordering); ``when``:
    ``"before_rebuild"`` or ``"after_rebuild"`` (see the module docstring); ``options``:
    keyword options of the ordering functions (e.g. ``leaf_size`` of morton-kdtree).
    ``auto`` only (:mod:`.auto`): ``candidates``; ``trial_rebuilds`` [-] rebuild cycles per
    trial window; ``trial_rounds`` [-] rounds before a candidate may be dropped (>= 2);
    ``max_trial_rounds`` [-]; ``margin`` [-] the relative slowness the race accepts (0.03);
    ``recheck_shift`` [box lengths] and ``recheck_histogram`` [-] start a new race."""

    method: str = "morton"
    every_rebuilds: int | None = 10
    every_steps: int | None = None
    when: str = "before_rebuild"
    candidates: tuple = ("cell", "morton", "morton-kdtree")
    trial_rebuilds: int = 1
    trial_rounds: int = 2
    max_trial_rounds: int = 12
    margin: float = 0.03
    recheck_shift: float = 0.1
    recheck_histogram: float = 0.2
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.method != "auto" and self.method not in ORDERINGS:
            raise ValueError(f"ordering method must be one of {', '.join(ORDERINGS)}, auto; "
                             f"got {self.method!r}")
        if self.every_steps is not None:
            if int(self.every_steps) < 1:
                raise ValueError(f"ordering every_steps must be >= 1, got {self.every_steps}")
            self.every_rebuilds = None
        elif self.every_rebuilds is None or int(self.every_rebuilds) < 1:
            raise ValueError(f"ordering every_rebuilds must be >= 1, got {self.every_rebuilds}")
        if self.when not in ("before_rebuild", "after_rebuild"):
            raise ValueError(f"ordering 'when' must be before_rebuild or after_rebuild, "
                             f"got {self.when!r}")
        for c in self.candidates:
            ordering(c)
        if not self.candidates:
            raise ValueError("ordering auto: at least one candidate method is needed")
        if int(self.trial_rebuilds) < 1 or int(self.trial_rounds) < 2:
            raise ValueError(f"ordering auto: trial_rebuilds must be >= 1 and trial_rounds "
                             f">= 2 (a spread needs two windows), got {self.trial_rebuilds} "
                             f"and {self.trial_rounds}")
        if int(self.max_trial_rounds) < int(self.trial_rounds):
            raise ValueError(f"ordering auto: max_trial_rounds ({self.max_trial_rounds}) must "
                             f"be >= trial_rounds ({self.trial_rounds})")
        if not 0.0 < float(self.margin) < 1.0:
            raise ValueError(f"ordering auto: margin must be in (0, 1), got {self.margin}")


def rebuild_due(sim) -> bool:
    """True when the coming step will rebuild the neighbour list anyway: the list is invalid,
    or the previous step's fused scan found a displacement above skin/2."""
    flag = getattr(type(sim), "rebuild_due", None)
    if flag is not None:
        return bool(sim.rebuild_due)
    return (not sim.neighbors.valid) or (not getattr(sim, "_list_still_valid", False))


class Reorderer:
    """The installed policy's state. Counts: ``reorders``, ``seconds`` (wall time spent
    computing and applying permutations [s]), ``method`` (the ordering in use; for auto the
    current choice), ``log`` (per reordering: step, method, seconds; for auto also one entry
    per trial window), ``choices`` (auto's decisions with every candidate's score [s/step]).
    ``clock``: the wall clock [s] step and reordering times are read from (replaceable: tests
    use a simulated one, the lockstep benchmark one that counts only this run's steps)."""

    def __init__(self, sim, policy: ReorderPolicy, clock=time.perf_counter):
        self.sim = sim
        self.policy = policy
        self.clock = clock
        self.reorders = 0
        self.seconds = 0.0
        self.log: list[dict] = []
        self.auto = AutoChooser(policy) if policy.method == "auto" else None
        self.method = self.auto.method if self.auto else policy.method
        self._last_step = 0
        self._rebuilds_at_last = 0
        self._seen = sim.neighbors.rebuilds
        self._natural_since = 0
        self._tick: float | None = None
        self._rebuilds_at_tick = sim.neighbors.rebuilds

    @property
    def choices(self) -> list[dict]:
        return self.auto.choices if self.auto else []

    # -- hooks -------------------------------------------------------------------------------
    def _time_step(self, sim) -> None:
        """Record the step that ended since the previous hook call (auto's trials only)."""
        if self.auto is None:
            return
        now = self.clock()
        r = sim.neighbors.rebuilds
        if self._tick is not None:
            self.auto.record_step(now - self._tick, r > self._rebuilds_at_tick)
        self._rebuilds_at_tick = r

    def _end_hook(self) -> None:
        if self.auto is not None:
            self._tick = self.clock()       # the next step starts now (after any reordering)

    def pre_force(self, sim) -> None:
        self._time_step(sim)
        if rebuild_due(sim) and self._should_reorder(
                sim, sim.neighbors.rebuilds - self._rebuilds_at_last):
            self._event(sim)
        self._end_hook()

    def post_step(self, sim) -> None:
        self._time_step(sim)
        r = sim.neighbors.rebuilds
        if r != self._seen or not self.reorders:
            natural = r - self._seen
            self._seen = r
            self._natural_since += natural
            if (self.reorders == 0 and r > 0) or (natural > 0 and
                                                  self._should_reorder(sim, self._natural_since)):
                self._event(sim)
                self._natural_since = 0
        self._end_hook()

    # -- decisions ---------------------------------------------------------------------------
    def _interval(self) -> int:
        if self.auto is not None and self.auto.in_trial:
            return int(self.policy.trial_rebuilds)
        return int(self.policy.every_rebuilds or 1)

    def _should_reorder(self, sim, rebuilds_since: int) -> bool:
        if self.reorders == 0:
            return True
        in_trial = self.auto is not None and self.auto.in_trial
        if self.policy.every_steps is not None and not in_trial:
            return sim.step_count - self._last_step >= int(self.policy.every_steps)
        return rebuilds_since >= self._interval()

    def _event(self, sim) -> None:
        if self.auto is not None:
            closed = len(self.auto.log)
            self.method = self.auto.next_method(sim.step_count, sim.state.x, sim.domain)
            self.log.extend(self.auto.log[closed:])        # the trial window just closed
        seconds = self._apply(sim, self.method)
        if self.auto is not None:
            self.auto.record_reorder(self.method, seconds)

    def _apply(self, sim, method: str) -> float:
        """Compute and apply ``method``'s permutation; returns its time on ``clock`` [s]."""
        t0 = self.clock()
        st = sim.state
        if method != "none" and st.n > 1:
            cutoff = 2.0 * float(st.radius.max()) + sim.skin
            perm = ordering(method)(st.x, st.radius, sim.domain, cutoff=cutoff,
                                    **self.policy.options)
            sim.permute(perm)
        seconds = self.clock() - t0
        self.seconds += seconds
        self.reorders += 1
        self._last_step = sim.step_count
        self._rebuilds_at_last = sim.neighbors.rebuilds
        self.log.append({"step": sim.step_count, "method": method, "seconds": seconds})
        return seconds

    # -- checkpoint -----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The counters that decide the next reordering (so a restart of a fixed method
        reorders at the steps the uninterrupted run does: bitwise). ``auto`` restarts its race
        (its choices depend on step timings, which no restart reproduces)."""
        return {"method": self.policy.method, "reorders": self.reorders,
                "last_step": self._last_step, "rebuilds_at_last": self._rebuilds_at_last,
                "seen": self._seen, "natural_since": self._natural_since}

    def load_state_dict(self, d: dict) -> None:
        if d.get("method") != self.policy.method:
            raise ValueError(f"reorderer state of method {d.get('method')!r}, this run "
                             f"reorders with {self.policy.method!r}")
        self.reorders = int(d["reorders"])
        self._last_step = int(d["last_step"])
        self._rebuilds_at_last = int(d["rebuilds_at_last"])
        self._seen = int(d["seen"])
        self._natural_since = int(d["natural_since"])
        self._tick = None

    def summary(self) -> dict:
        return {"method": self.policy.method, "in_use": self.method, "reorders": self.reorders,
                "reorder_seconds": self.seconds,
                "choices": self.choices}


def uninstall(sim) -> None:
    """Remove the installed reordering (if any): its hooks and its checkpointed state."""
    old = getattr(sim, "reorderer", None)
    if old is None:
        return
    sim.hooks = [h for h in sim.hooks if getattr(h.fn, "__self__", None) is not old]
    sim.components.pop("reorderer", None)
    sim.reorderer = None


def install(sim, policy: ReorderPolicy | str, clock=time.perf_counter) -> Reorderer:
    """Install ``policy`` (or a method name, with the default interval) on ``sim``; returns
    the :class:`Reorderer` holding its counts. ``clock``: see :class:`Reorderer`."""
    if isinstance(policy, str):
        policy = ReorderPolicy(policy)
    uninstall(sim)                      # replace the installed policy (e.g. the default)
    r = Reorderer(sim, policy, clock)
    sim.reorderer = r
    sim.components["reorderer"] = r
    # a fixed method acts only at rebuilds; auto also times every step
    quiet = r.auto is None
    if policy.when == "before_rebuild":
        sim.add_hook(r.pre_force, stage="pre_force", only_at_rebuilds=quiet)
    else:
        sim.add_hook(r.post_step, stage="post_step", only_at_rebuilds=quiet)
    return r
