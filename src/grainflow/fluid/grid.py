"""The uniform fluid grid over the domain box: cell-centred values (MFIX-Exa's layout), cell
size h = (hi - lo) / cells per axis, periodic where the domain is."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FluidGrid:
    """``cells`` (3,) int64 cells per axis over [``lo``, ``hi``] [m], ``periodic`` (3,) bool."""

    lo: np.ndarray
    hi: np.ndarray
    cells: np.ndarray
    periodic: np.ndarray

    @classmethod
    def over(cls, domain, cells) -> "FluidGrid":
        """The grid of ``cells`` (three integers >= 1; case-file key ``fluid.cells``) over a
        :class:`~grainflow.geometry.domain.Domain`."""
        arr = np.asarray(cells)
        if (arr.shape != (3,) or not np.issubdtype(arr.dtype, np.integer)
                or not np.all(arr >= 1)):
            raise ValueError(f"fluid.cells: expected three integers >= 1, got {cells!r}")
        return cls(np.array(domain.lo_array, dtype=np.float64),
                   np.array(domain.hi_array, dtype=np.float64), arr.astype(np.int64),
                   np.array(domain.periodic_array, dtype=np.bool_))

    @property
    def h(self) -> np.ndarray:
        """Cell size per axis [m]."""
        return (self.hi - self.lo) / self.cells

    @property
    def cell_volume(self) -> float:
        """[m^3]."""
        return float(np.prod(self.h))

    def centres(self, axis: int) -> np.ndarray:
        """Cell-centre coordinates along ``axis`` [m]."""
        return self.lo[axis] + (np.arange(self.cells[axis]) + 0.5) * self.h[axis]
