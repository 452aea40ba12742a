"""Result records of a validation case: metrics with reference, absolute error and tolerance."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Metric:
    """One checked quantity. ``error`` = |value - reference| (absolute, never signed), in the
    unit of the value; passes when error <= tolerance."""

    name: str
    value: float
    reference: float
    tolerance: float
    unit: str = ""
    note: str = ""

    @property
    def error(self) -> float:
        return abs(self.value - self.reference)

    @property
    def passed(self) -> bool:
        return bool(math.isfinite(self.value) and self.error <= self.tolerance)

    def as_dict(self) -> dict:
        return {"value": self.value, "reference": self.reference, "error": self.error,
                "tolerance": self.tolerance, "unit": self.unit, "passed": self.passed,
                "note": self.note}


@dataclass
class CaseResult:
    """Metrics of one validation case plus the curves behind them (for plots and reports)."""

    name: str
    metrics: list[Metric] = field(default_factory=list)
    curves: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return bool(self.metrics) and all(m.passed for m in self.metrics)

    def add(self, *args, **kwargs) -> Metric:
        m = Metric(*args, **kwargs)
        self.metrics.append(m)
        return m

    def failures(self) -> list[Metric]:
        return [m for m in self.metrics if not m.passed]

    def as_dict(self) -> dict:
        return {"metrics": {m.name: m.as_dict() for m in self.metrics}, "passed": self.passed,
                "info": self.info}
