"""The validation cases by name, and a runner for a selection of them (``grainflow validate``).

``CASES`` maps a case name to its ``run(quick=True, perturb=0.0, scheme="euler") -> CaseResult``,
in the order ``grainflow validate`` runs them when none is named (``hcs``, ``hopper`` and
``muller`` last: they are the slow ones, minutes on a few cores in quick mode).
"""

from __future__ import annotations

import time
from typing import Callable, Iterable, Optional

from . import binary, hcs, hertz, hopper, muller, oblique
from .metrics import CaseResult
from .schemes import SCHEMES as _SCHEMES

CASES: dict[str, Callable[..., CaseResult]] = {
    "binary": binary.run,
    "hertz": hertz.run,
    "oblique": oblique.run,
    "hcs": hcs.run,
    "hopper": hopper.run,
    "muller": muller.run,
}

#: Time-integration schemes the cases accept (grainflow.cases.schemes).
SCHEMES: tuple[str, ...] = _SCHEMES


def check_names(names: Optional[Iterable[str]]) -> list[str]:
    """The case names to run, in the order given, duplicates dropped; all of ``CASES`` (in
    registry order) when ``names`` is empty or None. Raises ValueError naming the valid cases
    when a name is unknown."""
    selected = list(dict.fromkeys(names or ()))
    if not selected:
        return list(CASES)
    unknown = [n for n in selected if n not in CASES]
    if unknown:
        raise ValueError(f"unknown validation case{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(repr(n) for n in unknown)}; "
                         f"valid: {', '.join(CASES)}")
    return selected


def check_scheme(scheme: str) -> str:
    """Return ``scheme`` if the cases support it, else raise ValueError listing the supported
    schemes."""
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; supported: {', '.join(SCHEMES)}")
    return scheme


def run_cases(names: Optional[Iterable[str]] = None, quick: bool = True, scheme: str = "euler",
              *, on_start: Optional[Callable[[str], None]] = None,
              on_done: Optional[Callable[[str, CaseResult], None]] = None,
              catch: bool = False) -> dict[str, CaseResult]:
    """Run the named cases (all when none) and return {name: CaseResult}, in run order.

    Names and scheme are checked before anything runs (ValueError on an unknown one).
    ``on_start(name)`` / ``on_done(name, result)`` are called around each case (progress
    reporting). Each result gets ``info["wall_time_s"]`` (wall-clock seconds of the case, JIT
    compilation included). With ``catch=True`` an exception raised by a case becomes a failing
    result with no metrics and ``info["error"]`` holding the message, so that one broken case
    does not hide the others; by default it propagates.
    """
    selected = check_names(names)
    check_scheme(scheme)
    results: dict[str, CaseResult] = {}
    for name in selected:
        if on_start is not None:
            on_start(name)
        start = time.perf_counter()
        try:
            res = CASES[name](quick=quick, scheme=scheme)
        except Exception as exc:  # noqa: BLE001 - reported as a failed case when catch=True
            if not catch:
                raise
            res = CaseResult(name)
            res.info["error"] = f"{type(exc).__name__}: {exc}"
        res.info["wall_time_s"] = time.perf_counter() - start
        results[name] = res
        if on_done is not None:
            on_done(name, res)
    return results
