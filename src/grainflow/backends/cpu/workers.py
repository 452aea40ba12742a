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
                 confirmations: int = 2):
        if max_workers < 1:
            raise ValueError(f"max_workers: must be >= 1, got {max_workers}")
        self.candidates = [max_workers] + ([1] if max_workers > 1 else [])
        self.window, self.probe = int(window), int(probe)
        self.min_exploit, self.max_exploit = int(min_exploit), int(max_exploit)
        self.margin = float(margin)
        self.confirmations = int(confirmations)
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
        return (self.probe if self._probing else self.window) - len(self._times)

    def record(self, seconds: float, steps: int = 1) -> int | None:
        """Add ``steps`` steps of ``seconds`` [s] each (a run of steps taken in one call
        reports its mean); returns the worker count to use from the next step when it
        changes, else None."""
        if not self.active or not math.isfinite(seconds):
            return None
        before = self.current
        while steps > 0:
            take = min(steps, self.steps_to_decision())
            self._times.extend([seconds] * take)
            steps -= take
            if self.steps_to_decision() <= 0:
                self._decide()
        return self.current if self.current != before else None

    def _decide(self) -> None:
        median = _median(self._times)
        self._times.clear()
        if self._probing:
            self._probing = False
            self.probes += 1
            if median < (1.0 - self.margin) * self._incumbent_score:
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
                self.current = [c for c in self.candidates if c != self._chosen][0]

    def state_dict(self) -> dict:
        return {"current": self.current, "probes": self.probes, "switches": self.switches}
