"""When to reorder during a run: every N neighbour-list rebuilds (or steps), and ``auto``.

:func:`install` adds the hook that applies a :class:`ReorderPolicy` to a Simulation and
returns the :class:`Reorderer` that keeps the counts (reorders, reorder seconds, extra
rebuilds, the method ``auto`` chose). Two timings:

- ``when="before_rebuild"`` (default): a ``pre_force`` hook permutes at the start of a step
  in which the neighbour list is going to be rebuilt anyway (the previous step's scan found a
  displacement above skin/2, or the list is invalid), so the rebuild that follows is the one
  that uses the new order and the reordering costs no extra rebuild;
- ``when="after_rebuild"``: a ``post_step`` hook watching ``sim.neighbors.rebuilds`` permutes
  right after a rebuild happened (the order of the grid the list was just built on);
  :meth:`Simulation.permute` renumbers the valid list with the particles
  (:meth:`NeighborList.permute`), so this costs no extra rebuild either and the rebuild
  schedule is the unpermuted run's.

``auto`` times each candidate ordering for ``trial_rebuilds`` rebuild cycles (``trial_rounds``
times, interleaved, keeping each candidate's best), scores it as wall seconds per step plus its
own reorder time amortised over the reorder interval, keeps the fastest, and re-runs the trials
when the particle distribution has changed: the bounding box moved by more than
``recheck_shift`` box lengths, or the occupancy histogram of a 4 x 4 x 4 grid moved by more
than ``recheck_histogram`` in L1 distance.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import ORDERINGS, ordering

HIST_CELLS = 4


@dataclass
class ReorderPolicy:
    """Which ordering, and how often. ``method``: a key of ``ORDERINGS`` or ``"auto"``;
    ``every_rebuilds`` [-] (reorder at every N-th neighbour rebuild) or ``every_steps`` [-]
    (at the first rebuild at least N steps after the last reordering); ``when``:
    ``"before_rebuild"`` or ``"after_rebuild"`` (see the module docstring); ``options``:
    keyword options of the ordering functions (e.g. ``leaf_size`` of morton-kdtree)."""

    method: str = "morton"
    every_rebuilds: int | None = 10
    every_steps: int | None = None
    when: str = "before_rebuild"
    candidates: tuple = ("cell", "morton", "morton-kdtree")
    trial_rebuilds: int = 2
    trial_rounds: int = 1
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
        if int(self.trial_rebuilds) < 1 or int(self.trial_rounds) < 1:
            raise ValueError("ordering auto: trial_rebuilds and trial_rounds must be >= 1")


def rebuild_due(sim) -> bool:
    """True when the coming step will rebuild the neighbour list anyway: the list is invalid,
    or the previous step's fused scan found a displacement above skin/2."""
    flag = getattr(type(sim), "rebuild_due", None)
    if flag is not None:
        return bool(sim.rebuild_due)
    return (not sim.neighbors.valid) or (not getattr(sim, "_list_still_valid", False))


def distribution_signature(x: np.ndarray, domain) -> tuple[np.ndarray, np.ndarray]:
    """(bounding box / box length (6,), occupancy fractions of a 4 x 4 x 4 grid (64,))."""
    lo, length = domain.lo_array, domain.length
    u = (x - lo) / length
    per = domain.periodic_array
    u[:, per] -= np.floor(u[:, per])
    u = np.nan_to_num(np.clip(u, 0.0, 1.0 - 1e-12))
    bbox = np.concatenate([u.min(0), u.max(0)]) if x.shape[0] else np.zeros(6)
    c = (u * HIST_CELLS).astype(np.int64)
    flat = (c[:, 2] * HIST_CELLS + c[:, 1]) * HIST_CELLS + c[:, 0]
    hist = np.bincount(flat, minlength=HIST_CELLS ** 3).astype(float)
    return bbox, hist / max(1, x.shape[0])


class Reorderer:
    """The installed policy's state. Counts: ``reorders``, ``seconds`` (wall time spent
    computing and applying permutations [s]), ``method`` (the ordering in use; for auto the current choice), ``log``
    (per reordering: step, method, seconds; for auto trials also the score [s/step])."""

    def __init__(self, sim, policy: ReorderPolicy):
        self.sim = sim
        self.policy = policy
        self.reorders = 0
        self.seconds = 0.0
        self.log: list[dict] = []
        self.auto = policy.method == "auto"
        self.method = policy.candidates[0] if self.auto else policy.method
        self.choices: list[dict] = []
        self._last_step = 0
        self._rebuilds_at_last = 0
        self._seen = sim.neighbors.rebuilds
        self._natural_since = 0
        self._tick = time.perf_counter()
        # auto state
        self._phase = "trial" if self.auto else "fixed"
        self._queue: list[str] = (list(policy.candidates) * int(policy.trial_rounds)
                                  if self.auto else [])
        self._window: dict | None = None
        self._scores: dict[str, list[float]] = {}
        self._signature = None

    # -- hooks -------------------------------------------------------------------------------
    def pre_force(self, sim) -> None:
        self._tick = time.perf_counter()
        if not rebuild_due(sim):
            return
        if self._should_reorder(sim, sim.neighbors.rebuilds - self._rebuilds_at_last):
            self._event(sim)

    def post_step(self, sim) -> None:
        self._tick = time.perf_counter()
        r = sim.neighbors.rebuilds
        if r == self._seen and self.reorders:
            return
        natural = r - self._seen
        self._seen = r
        self._natural_since += natural
        if (self.reorders == 0 and r > 0) or (natural > 0 and
                                              self._should_reorder(sim, self._natural_since)):
            self._event(sim)
            self._natural_since = 0

    # -- decisions ---------------------------------------------------------------------------
    def _interval(self) -> int:
        if self._phase == "trial":
            return int(self.policy.trial_rebuilds)
        return int(self.policy.every_rebuilds or 1)

    def _should_reorder(self, sim, rebuilds_since: int) -> bool:
        if self.reorders == 0:
            return True
        if self.policy.every_steps is not None and self._phase != "trial":
            return sim.step_count - self._last_step >= int(self.policy.every_steps)
        return rebuilds_since >= self._interval()

    def _event(self, sim) -> None:
        if self.auto:
            self._auto_event(sim)
        self._apply(sim, self.method)

    def _auto_event(self, sim) -> None:
        p = self.policy
        w = self._window
        if w is not None and self._phase == "trial":
            steps = max(1, sim.step_count - w["step"])
            cycles = max(1, sim.neighbors.rebuilds - w["rebuilds"])
            if p.every_steps is not None:
                amortise = float(p.every_steps)
            else:
                amortise = float(p.every_rebuilds) * steps / cycles
            score = (self._tick - w["t"]) / steps + w["cost"] / max(1.0, amortise)
            self._scores.setdefault(w["method"], []).append(score)
            self.log.append({"step": sim.step_count, "trial": w["method"], "score": score})
        self._window = None
        if self._phase == "exploit":
            bbox, hist = distribution_signature(sim.state.x, sim.domain)
            bbox0, hist0 = self._signature
            if (np.abs(bbox - bbox0).max() > p.recheck_shift
                    or np.abs(hist - hist0).sum() > p.recheck_histogram):
                self._phase = "trial"
                self._queue = list(p.candidates) * int(p.trial_rounds)
                self._scores = {}
        if self._phase == "trial":
            if self._queue:
                self.method = self._queue.pop(0)
                self._window = {"method": self.method}
                return
            best = min(self._scores, key=lambda m: min(self._scores[m]))
            self.method = best
            self._phase = "exploit"
            self._signature = distribution_signature(sim.state.x, sim.domain)
            self.choices.append({"step": sim.step_count, "method": best,
                                 "scores": {m: min(s) for m, s in self._scores.items()}})

    def _apply(self, sim, method: str) -> None:
        t0 = time.perf_counter()
        st = sim.state
        if method != "none" and st.n > 1:
            cutoff = 2.0 * float(st.radius.max()) + sim.skin
            perm = ordering(method)(st.x, st.radius, sim.domain, cutoff=cutoff,
                                    **self.policy.options)
            sim.permute(perm)
        t1 = time.perf_counter()
        self.seconds += t1 - t0
        self.reorders += 1
        self._last_step = sim.step_count
        self._rebuilds_at_last = sim.neighbors.rebuilds
        self.log.append({"step": sim.step_count, "method": method, "seconds": t1 - t0})
        if self._window is not None:
            self._window.update(t=t1, step=sim.step_count, rebuilds=sim.neighbors.rebuilds,
                                cost=t1 - t0)

    def summary(self) -> dict:
        return {"method": self.policy.method, "in_use": self.method, "reorders": self.reorders,
                "reorder_seconds": self.seconds,
                "choices": self.choices}


def install(sim, policy: ReorderPolicy | str) -> Reorderer:
    """Install ``policy`` (or a method name, with the default interval) on ``sim``; returns
    the :class:`Reorderer` holding its counts."""
    if isinstance(policy, str):
        policy = ReorderPolicy(policy)
    r = Reorderer(sim, policy)
    if policy.when == "before_rebuild":
        sim.add_hook(r.pre_force, stage="pre_force")
    else:
        sim.add_hook(r.post_step, stage="post_step")
    return r
