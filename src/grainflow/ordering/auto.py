"""The ``auto`` ordering: time the candidates on the running system and keep the fastest.

A trial window applies one candidate for ``trial_rebuilds`` neighbour-rebuild cycles. The
candidates take turns in rounds of alternating direction (A B C, C B A, A B C, ...), so a slow
drift of the machine's speed (other jobs, the host of a virtual machine) falls on all of them
alike. During a window the hook records the wall time of every step [s] and whether the step
rebuilt the neighbour list; the window's score [s/step] (:func:`trial_score`) is

    score = m0 + (m1 - m0) / S + t_reorder / (every * S)

with m0 and m1 the median wall time of the window's steps without and with a rebuild [s],
S [steps/rebuild] the rebuild interval of the whole trial phase (a property of the physics, the
same for every candidate, so that a candidate whose windows fell on slower-moving particles is
not favoured), ``every`` the reorder interval in rebuilds and t_reorder the window's reordering
[s]. Medians inside a window: a step that another process interrupted (+10 .. +100 %) moves a
mean of 30 steps by a few per cent, the size of the differences to rank, and a median by nothing.

The first window of a run is a warm-up, not scored: it holds the first neighbour build,
the first-touch page faults of new arrays and any compilation (its rebuild step measured 2.5x
a later one at N = 1e5). The windows of one candidate are then samples of its cost, and the trials are a race
(Maron & Moore 1994, "Hoeffding races"; Birattari et al. 2002, "F-race"): after every even
round from ``trial_rounds`` on (even: with alternating order a linear drift of the machine then
adds the same to every candidate's mean), with b the candidate of lowest mean score, every
other candidate c for which the one-sided 97.5 % upper confidence bound (Welch, Student t) of
mean_b - mean_c is below ``margin * mean_c`` is dropped: even if c were faster, it would be
faster by less than the margin. The race ends when b alone is left, or after
``max_trial_rounds`` rounds (then b is kept and the decision is logged as unresolved). (A
test paired by round was tried and rejected: when the drift is fast compared with a round,
the windows of a round are not close enough in time and the paired test is overconfident; in
the simulated-clock tests it chose a 5 % slower candidate as "resolved" in 2 of 6 seeds.) So the
length of the trials adapts to the noise of the machine: on a quiet machine two rounds decide,
on a noisy one the race runs longer rather than guess.

The choice is re-examined when the particle distribution has changed: the bounding box moved
by more than ``recheck_shift`` box lengths, or the occupancy histogram of a 4 x 4 x 4 grid
moved by more than ``recheck_histogram`` (L1 distance).
"""

from __future__ import annotations

import numpy as np

HIST_CELLS = 4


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


def trial_score(step_seconds: np.ndarray, rebuilt: np.ndarray, steps_per_rebuild: float,
                reorder_seconds: float, reorder_interval_steps: float) -> float:
    """Expected wall time per step [s] of one candidate (module docstring): the median step
    without a rebuild, plus the median excess of a rebuild step over it spread over
    ``steps_per_rebuild`` [-], plus ``reorder_seconds`` [s] spread over
    ``reorder_interval_steps`` [-]. ``step_seconds`` [s] and ``rebuilt`` (bool) per step."""
    t = np.asarray(step_seconds, dtype=float)
    rebuilt = np.asarray(rebuilt, dtype=bool)
    if t.size == 0:
        return float("inf")
    plain = t[~rebuilt]
    base = float(np.median(plain)) if plain.size else float(np.median(t))
    excess = max(0.0, float(np.median(t[rebuilt])) - base) if rebuilt.any() else 0.0
    return (base + excess / max(1.0, steps_per_rebuild)
            + reorder_seconds / max(1.0, reorder_interval_steps))


def upper_bound(a: np.ndarray, b: np.ndarray, confidence: float = 0.975) -> float:
    """One-sided upper confidence bound of mean(a) - mean(b) (Welch's t, unequal variances);
    +inf when either has fewer than two samples."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        return float("inf")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = np.sqrt(va + vb)
    if se == 0.0:
        return float(a.mean() - b.mean())
    dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    from scipy.stats import t as student_t
    return float(a.mean() - b.mean() + student_t.ppf(confidence, dof) * se)


class AutoChooser:
    """The trial / exploit state machine of ``auto`` (module docstring). The :class:`Reorderer`
    calls :meth:`next_method` at every reordering event, :meth:`record_step` after every step
    and :meth:`record_reorder` after every reordering. ``choices`` holds, per decision, the
    step, the method chosen, every candidate's mean score [s/step], the number of rounds and
    whether the race was resolved; ``log`` one entry per trial window (step, candidate,
    score [s/step], steps)."""

    def __init__(self, policy):
        self.policy = policy
        self.candidates = tuple(policy.candidates)
        self.phase = "trial"
        self.method = self.candidates[0]
        self.choices: list[dict] = []
        self.log: list[dict] = []
        self._start_race()
        self._signature = None
        self._warm_up = True          # the run's first window is not scored (see next_method)

    def _start_race(self) -> None:
        self.phase = "trial"
        self._alive = list(self.candidates)
        self._round = 0
        self._queue = list(self._alive)
        self._windows: list[dict] = []         # method, steps [(s, rebuilt)], reorder [s]
        self._open: dict | None = None

    @property
    def in_trial(self) -> bool:
        return self.phase == "trial"

    def record_step(self, seconds: float, rebuilt: bool) -> None:
        """One step's wall time [s]; counted for the candidate of the open trial window."""
        if self._open is not None:
            self._open["steps"].append((float(seconds), bool(rebuilt)))

    def record_reorder(self, method: str, seconds: float) -> None:
        """The wall time [s] of the reordering that opened the current trial window."""
        if self._open is not None and self._open["method"] == method:
            self._open["reorder"] = float(seconds)

    def _steps_per_rebuild(self) -> float:
        steps = [s for w in self._windows for s in w["steps"]]
        return len(steps) / max(1, sum(1 for _, r in steps if r))

    def window_scores(self) -> dict[str, dict[int, float]]:
        """Per candidate and round, the :func:`trial_score` [s/step] of its closed window."""
        per_rebuild = self._steps_per_rebuild()
        p = self.policy
        interval = (float(p.every_steps) if p.every_steps is not None
                    else float(p.every_rebuilds) * per_rebuild)
        out: dict[str, dict[int, float]] = {}
        for w in self._windows:
            t = np.array([a for a, _ in w["steps"]])
            r = np.array([b for _, b in w["steps"]], dtype=bool)
            out.setdefault(w["method"], {})[w["round"]] = trial_score(
                t, r, per_rebuild, w["reorder"], interval)
        return out

    def _close_window(self, step: int) -> None:
        w, self._open = self._open, None
        if w is None or not w["steps"]:
            return
        self._windows.append(w)
        self.log.append({"step": step, "trial": w["method"], "round": w["round"],
                         "score": float(self.window_scores()[w["method"]][w["round"]]),
                         "steps": len(w["steps"])})

    def _end_of_round(self, step: int, x, domain) -> bool:
        """Drop the candidates the race has settled; True when the race is over."""
        p = self.policy
        self._round += 1
        scores = self.window_scores()
        means = {m: float(np.mean(list(scores[m].values())))
                 for m in self._alive if m in scores}
        best = min(means, key=means.get)
        if self._round >= int(p.trial_rounds) and self._round % 2 == 0:
            # only after even rounds: with alternating order, a linear drift of the machine
            # then adds the same to every candidate's mean
            best_scores = np.array(list(scores[best].values()))
            self._alive = [m for m in self._alive if m == best or m not in scores
                           or upper_bound(best_scores, np.array(list(scores[m].values())))
                           >= p.margin * means[m]]
        resolved = self._alive == [best]
        if not resolved and self._round < int(p.max_trial_rounds):
            forward = self._round % 2 == 0
            self._queue = list(self._alive) if forward else list(reversed(self._alive))
            return False
        self.method = best
        self.phase = "exploit"
        self._signature = distribution_signature(x, domain)
        self.choices.append({"step": step, "method": best,
                             "scores": {m: float(np.mean(list(v.values())))
                                        for m, v in scores.items()},
                             "rounds": self._round, "resolved": resolved})
        return True

    def next_method(self, step: int, x: np.ndarray, domain) -> str:
        """The method to apply at this reordering event (step ``step``, positions ``x``)."""
        p = self.policy
        self._close_window(step)
        if self.phase == "exploit":
            bbox, hist = distribution_signature(x, domain)
            bbox0, hist0 = self._signature
            if (np.abs(bbox - bbox0).max() > p.recheck_shift
                    or np.abs(hist - hist0).sum() > p.recheck_histogram):
                self._start_race()
        if self._warm_up:
            # the first window of a run holds the first neighbour build, first-touch page
            # faults of new arrays and any compilation: run it with the first candidate and
            # drop it, or it would be scored 10-30 % slow
            self._warm_up = False
            self.method = self.candidates[0]
            return self.method
        if self.phase == "trial":
            if not self._queue and self._end_of_round(step, x, domain):
                return self.method
            self.method = self._queue.pop(0)
            self._open = {"method": self.method, "steps": [], "reorder": 0.0,
                          "round": self._round}
        return self.method
