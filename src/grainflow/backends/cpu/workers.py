"""How many worker threads run the CPU backend's chunks: measured, not assumed.

The backend always cuts its work into ``chunks`` pieces (one per configured thread), so the
arithmetic, and therefore every result, is the same whatever the number of workers that execute
those chunks: a chunk is summed in its own buffer and the buffers in chunk order. The number
of workers only changes the speed, and the best number depends on what else runs on the
machine. Alone, all workers win on large systems (OpenMP workers spin between the parallel
regions and pick the next one up at once). When other processes want the same cores, a
parallel region waits for its slowest worker, and a worker that has lost its core stalls every
region: two runs of two threads each on two cores ran 4-11x slower each than alone (issue 12;
docs/benchmarks.md), while one worker each loses only its share of a core.

:class:`WorkerChooser` therefore races the candidates (all workers, one worker) on the step
times the Simulation reports. The current choice is scored by the median step time of its
latest window of ``window`` steps (a step interrupted by another process, or one that rebuilds
the list, does not move a median); the challenger is probed for a shorter window of ``probe``
steps and taken only if its median is below the current one by ``margin`` (25 %: this shared
machine's step times wander by tens of per cent from minute to minute, while a contended
parallel region costs several times more) in ``confirmations`` probes in a row. The probes come
after a run of windows that doubles while the same choice keeps winning (``min_exploit`` to
``max_exploit`` windows) and falls back to ``min_exploit`` after a switch, so a change of load
is noticed within one run. Cost when nothing changes: ``probe`` steps at the other setting per
``max_exploit * window`` steps (0.4 % with the defaults).

A stalled setting costs milliseconds per step where the other takes tens of microseconds
(the 2,000-particle built-in case on two workers beside two busy loops: about 12 ms, inferred
from a loaded run's time, against 88 us on one worker), so the steps spent on it are what a loaded run loses: a probe whose first
``probe_first`` steps have a median above the incumbent's (``abort`` times it) has lost at
once, and a probe faster than the incumbent by ``decisive`` (90 %: a stall; no noise of an
idle machine moves the median of a full window that far) switches without the confirmation
(docs/benchmarks.md, "Tenth session of the engine issue"). The first window stays ``window``
steps long: the start of a run (loading the compiled kernels, the first rebuilds: 74 ms, then
a run of 10 steps at 1.5 ms each on the built-in case) must not set the score the first probe
is compared with. The first step of a probe is not scored: after a change of the worker count
the pool's first regions wake their threads (80 us against 47 us on the built-in case on an
idle machine), and a run of steps taken in one call reports one mean, which a median cannot
separate.
"""

from __future__ import annotations

import math


def _median(values: list[float]) -> float:
    v = sorted(values)
    return v[len(v) // 2]


class WorkerChooser:
    """Chooses the worker count between ``max_workers`` (the default) and 1 from step times
    [s] (:meth:`record`)."""

    def __init__(self, max_workers: int, window: int = 32, probe: int = 12,
                 min_exploit: int = 8, max_exploit: int = 256, margin: float = 0.25,
                 confirmations: int = 2, probe_first: int = 3, abort: float = 1.0,
                 decisive: float = 0.9, settle: int = 1):
        if max_workers < 1:
            raise ValueError(f"max_workers: must be >= 1, got {max_workers}")
        if not 1 <= probe_first <= probe:
            raise ValueError(f"probe_first: expected 1 .. probe ({probe}), got {probe_first}")
        self.candidates = [max_workers] + ([1] if max_workers > 1 else [])
        self.window, self.probe = int(window), int(probe)
        self.min_exploit, self.max_exploit = int(min_exploit), int(max_exploit)
        self.margin = float(margin)
        self.confirmations = int(confirmations)
        self.probe_first, self.abort = int(probe_first), float(abort)
        self.decisive = float(decisive)
        self.settle = int(settle)
        self._settle_left = 0
        self._checked = False
        self.current = max_workers
        self._wins = 0
        self.probes = 0
        self.switches = 0
        self._times: list[float] = []
        self._incumbent_score = math.inf
        self._chosen = max_workers
        self._probing = False
        self._exploit_len = self.min_exploit
        self._exploit_left = 1                 # one window of the default, then a first probe

    @property
    def active(self) -> bool:
        return len(self.candidates) > 1

    def steps_to_decision(self) -> int:
        """Steps still to be recorded before the next decision (a window or probe ends)."""
        if not self.active:
            return 1 << 30
        if self._probing:
            if self._settle_left > 0:
                return self._settle_left
            return (self.probe if self._checked else self.probe_first) - len(self._times)
        return self.window - len(self._times)

    def record(self, seconds: float, steps: int = 1) -> int | None:
        """Add ``steps`` steps of ``seconds`` [s] each (a run of steps taken in one call
        reports its mean); returns the worker count to use from the next step when it
        changes, else None."""
        if not self.active or not math.isfinite(seconds):
            return None
        before = self.current
        while steps > 0:
            take = min(steps, self.steps_to_decision())
            steps -= take
            if self._probing and self._settle_left > 0:
                self._settle_left -= take                # the probe's first steps: not scored
                continue
            self._times.extend([seconds] * take)
            if self.steps_to_decision() <= 0:
                self._decide()
        return self.current if self.current != before else None

    def _decide(self) -> None:
        median = _median(self._times)
        if self._probing and not self._checked:
            self._checked = True
            if median <= self.abort * self._incumbent_score and len(self._times) < self.probe:
                return                                   # not behind: finish the probe
        self._times.clear()
        if self._probing:
            self._probing = False
            self._checked = False
            self.probes += 1
            if median < (1.0 - self.decisive) * self._incumbent_score:
                self._chosen = self.current              # far faster: no confirmation
                self.switches += 1
                self._wins = 0
                self._exploit_len = self.min_exploit
                self._exploit_left = self._exploit_len
            elif median < (1.0 - self.margin) * self._incumbent_score:
                self._wins += 1
                if self._wins >= self.confirmations:     # won every probe of a row: switch
                    self._chosen = self.current
                    self.switches += 1
                    self._wins = 0
                    self._exploit_len = self.min_exploit
                    self._exploit_left = self._exploit_len
                else:                                    # confirm after one more window
                    self._exploit_left = 1
            else:
                self._wins = 0
                self._exploit_len = min(2 * self._exploit_len, self.max_exploit)
                self._exploit_left = self._exploit_len
            self.current = self._chosen
        else:
            self._incumbent_score = median
            self._exploit_left -= 1
            if self._exploit_left <= 0:
                self._probing = True
                self._settle_left = self.settle
                self.current = [c for c in self.candidates if c != self._chosen][0]

    def state_dict(self) -> dict:
        return {"current": self.current, "probes": self.probes, "switches": self.switches}
