"""Outlets: a plane or a region that removes the particles reaching it and records the removed
count and mass against time (a monitor column and a CSV), for discharge rates.

An outlet runs as a ``post_step`` hook every step; removal does not force a neighbour-list
rebuild (:meth:`Simulation.remove_particles`), so it is cheap at any rate. A plane outlet
declares its plane as the hook's watch plane (:class:`~grainflow.simulation.Hook`): the
steps between two crossings still run in one backend call. The mass balance
``particles added = particles in the domain + particles removed`` holds at every step
(:attr:`Simulation.added_count`, :attr:`Simulation.removed_count`).
"""

from __future__ import annotations

import os

import numpy as np


class Outlet:
    """Removes particles whose centre is past the plane through ``point`` [m] along ``normal``
    ((x - point) . normal > 0: the normal points out of the domain into the outlet), or inside
    ``region`` (a :mod:`~grainflow.geometry.regions` region; the centre counts). Records each
    removal event (time [s], count, mass [kg]); :attr:`removed_count` and :attr:`removed_mass`
    are the totals. ``csv_path``: the events are appended there as they happen (so a run that
    dies keeps them)."""

    def __init__(self, name: str, point=None, normal=None, region=None,
                 csv_path: str | None = None):
        if (point is None) != (normal is None):
            raise ValueError(f"outlet '{name}': give point and normal together")
        if (point is None) == (region is None):
            raise ValueError(f"outlet '{name}': give a plane (point, normal) or a region")
        self.name = name
        self.region = region
        if point is not None:
            n = np.asarray(normal, float)
            norm = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
            if not norm > 0:
                raise ValueError(f"outlet '{name}': normal must be a non-zero 3-vector, got "
                                 f"{normal}")
            self.point = np.asarray(point, float)
            self.normal = n / norm
        else:
            self.point = self.normal = None
        self.csv_path = csv_path
        self.removed_count = 0
        self.removed_mass = 0.0
        self.times: list[float] = []
        self.counts: list[int] = []
        self.masses: list[float] = []

    @property
    def watch_planes(self) -> np.ndarray | None:
        """(1, 6) unit normal and point [m] of a plane outlet (it removes nothing while no
        centre is past it); None for a region."""
        if self.point is None:
            return None
        return np.concatenate([self.normal, self.point])[None, :]

    def attach(self, sim) -> "Outlet":
        sim.add_hook(self.apply, "post_step", watch_planes=self.watch_planes)
        sim.components[f"outlet:{self.name}"] = self
        if self.csv_path is not None:
            self.start_csv(self.csv_path, append=os.path.exists(self.csv_path))
        return self

    def start_csv(self, path: str, append: bool = False) -> None:
        """Record the removal events in ``path`` from now on (``append``: continue a file of
        a run being restarted, dropping rows after the restart time)."""
        self.csv_path = path
        if append and os.path.exists(path):
            t_now = self.times[-1] if self.times else -np.inf
            with open(path) as fh:
                lines = fh.readlines()
            keep = [lines[0]] + [ln for ln in lines[1:]
                                 if ln.strip() and float(ln.split(",")[0]) <= t_now]
            with open(path, "w") as fh:
                fh.writelines(keep)
            return
        with open(path, "w") as fh:
            fh.write("time,count,mass,removed_count,removed_mass\n")

    def selects(self, x: np.ndarray) -> np.ndarray:
        """True where a particle centre at ``x`` (n, 3) [m] is in the outlet."""
        if self.region is not None:
            return self.region.contains(x, 0.0)
        return (x - self.point) @ self.normal > 0.0

    def apply(self, sim) -> None:
        st = sim.state
        if st.n == 0:
            return
        mask = self.selects(st.x)
        if not mask.any():
            return
        mass = float(st.mass[mask].sum())
        count = sim.remove_particles(mask)
        self.removed_count += count
        self.removed_mass += mass
        self.times.append(sim.time)
        self.counts.append(count)
        self.masses.append(mass)
        if self.csv_path is not None:
            with open(self.csv_path, "a") as fh:
                fh.write(f"{sim.time:.9g},{count},{mass:.9g},{self.removed_count},"
                         f"{self.removed_mass:.9g}\n")

    def history(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times [s], cumulative count, cumulative mass [kg]) after each removal event."""
        return (np.asarray(self.times), np.cumsum(self.counts, dtype=np.int64),
                np.cumsum(self.masses))

    def diagnostics(self) -> dict[str, float]:
        return {f"removed_count_{self.name}": self.removed_count,
                f"removed_mass_{self.name}": self.removed_mass}

    def state_dict(self) -> dict:
        return {"removed_count": self.removed_count, "removed_mass": self.removed_mass,
                "times": self.times, "counts": self.counts, "masses": self.masses}

    def load_state_dict(self, d: dict) -> None:
        self.removed_count = int(d["removed_count"])
        self.removed_mass = float(d["removed_mass"])
        self.times, self.counts, self.masses = list(d["times"]), list(d["counts"]), list(d["masses"])
