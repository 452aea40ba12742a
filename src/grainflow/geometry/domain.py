"""The simulation box: lower and upper corners [m] and periodicity per axis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import prange

from ..jit import cpu_launcher


@dataclass(frozen=True)
class Domain:
    """Axis-aligned box [lo, hi] [m]. Periodic axes wrap; on the others a particle centre must
    stay inside the box (bound it with walls), or the run stops with an error."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    periodic: tuple[bool, bool, bool] = (False, False, False)

    def __post_init__(self):
        lo = np.asarray(self.lo, dtype=float)
        hi = np.asarray(self.hi, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or len(self.periodic) != 3:
            raise ValueError("domain: lo, hi and periodic need 3 entries each")
        if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)) or np.any(hi <= lo):
            raise ValueError(f"domain: need hi > lo on every axis, got lo={self.lo}, hi={self.hi}")
        # kernel-ready arrays, built once (read-only: the domain is immutable)
        per = np.asarray(self.periodic, dtype=np.bool_)
        for name, arr in (("_lo", lo), ("_hi", hi), ("_length", hi - lo), ("_periodic", per)):
            arr = np.array(arr)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def lo_array(self) -> np.ndarray:
        """Lower corner [m] as a read-only float64 array."""
        return self._lo

    @property
    def hi_array(self) -> np.ndarray:
        """Upper corner [m] as a read-only float64 array."""
        return self._hi

    @property
    def length(self) -> np.ndarray:
        """Edge lengths hi - lo [m], read-only."""
        return self._length

    @property
    def periodic_array(self) -> np.ndarray:
        """Periodicity per axis as a read-only bool array."""
        return self._periodic

    @property
    def volume(self) -> float:
        return float(np.prod(self.length))

    def wrap(self, x: np.ndarray) -> None:
        """Map positions on periodic axes back into [lo, hi), in place:
        x = lo + mod(x - lo, L) where x is outside (:func:`wrap_positions`)."""
        if self.periodic_array.any() and x.shape[0]:
            wrap_positions(x, self.lo_array, self.length, self.periodic_array)


@cpu_launcher
def wrap_positions(x, lo, length, periodic):
    """x[i, a] = lo[a] + mod(x[i, a] - lo[a], length[a]) [m] on the periodic axes, in place,
    for the coordinates outside [lo, lo + length) (NumPy's floating mod: the result has the
    sign of the divisor); a coordinate inside is left as it is: the formula would move some by
    an ulp, and the floating mod cost most of a rebuild's wrap (0.3 ms of 4.5 at N = 1e4)."""
    for i in prange(x.shape[0]):
        for a in range(3):
            if periodic[a]:
                v = x[i, a]
                if not (lo[a] <= v < lo[a] + length[a]):
                    x[i, a] = lo[a] + np.mod(v - lo[a], length[a])
