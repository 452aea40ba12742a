"""Run-time particle sources: pouring particles into a region at a rate, without overlaps.

A :class:`PourSource` runs as a ``pre_force`` hook. Every ``interval`` seconds of simulated
time it inserts the particles that are due, ``rate`` x (elapsed time since ``start``) minus
those already inserted, at uniform random positions of its region (spheres wholly inside),
rejecting any candidate that would overlap a particle already there, another new one or a
wall. Particles that find no room in one insertion are not lost: they are owed, and inserted
in a later one (:attr:`owed` reports how many are owed now). Insertion invalidates the
neighbour list, so a shorter ``interval`` costs more rebuilds.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..landing import landing_tolerance


class PourSource:
    """Pour spheres of ``radius`` [m] (or uniform in [radius_min, radius_max]) of ``material``
    into ``region`` at ``rate`` [particles/s] from ``start`` to ``stop`` [s] (``stop`` None:
    until ``count`` particles have been inserted, or forever), every ``interval`` [s], with
    initial ``velocity`` [m/s]. ``max_attempts`` candidate positions are tried per particle
    due. ``seed`` seeds the source's own random generator (checkpointed)."""

    def __init__(self, name: str, region, rate: float, radius: float | None = None,
                 radius_min: float | None = None, radius_max: float | None = None,
                 material: str | None = None, velocity=(0.0, 0.0, 0.0), start: float = 0.0,
                 stop: float | None = None, count: int | None = None, interval: float = 1e-3,
                 max_attempts: int = 30, seed: int = 0):
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"pour source '{name}': rate must be > 0 particles/s, got {rate}")
        if not interval > 0:
            raise ValueError(f"pour source '{name}': interval must be > 0 s, got {interval}")
        if radius is None and (radius_min is None or radius_max is None):
            raise ValueError(f"pour source '{name}': give radius, or radius_min and radius_max")
        self.name = name
        self.region = region
        self.rate = float(rate)
        self.radius = radius
        self.radius_min = radius_min if radius is None else radius
        self.radius_max = radius_max if radius is None else radius
        if not 0 < self.radius_min <= self.radius_max:
            raise ValueError(f"pour source '{name}': need 0 < radius_min <= radius_max, got "
                             f"{self.radius_min}, {self.radius_max}")
        self.material = material
        self.velocity = np.asarray(velocity, float)
        self.start = float(start)
        self.stop = None if stop is None else float(stop)
        self.count = count
        self.interval = float(interval)
        self.max_attempts = int(max_attempts)
        self.rng = np.random.default_rng(seed)
        self.inserted = 0
        self.owed = 0
        """Particles due at the last insertion that found no room (inserted later)."""
        self.next_time = self.start

    def attach(self, sim) -> "PourSource":
        sim.add_hook(self.apply, "pre_force")
        sim.expect_particles(self.radius_min, self.material)
        sim.components[f"source:{self.name}"] = self
        return self

    def due(self, time: float) -> int:
        """Particles that should have been inserted by ``time`` [s], minus those inserted."""
        t_end = time if self.stop is None else min(time, self.stop)
        target = int(math.floor(self.rate * max(0.0, t_end - self.start) + 1e-9))
        if self.count is not None:
            target = min(target, self.count)
        return max(0, target - self.inserted)

    def apply(self, sim) -> None:
        tol = landing_tolerance(sim.time)
        if sim.time < self.next_time - tol:
            return
        while self.next_time <= sim.time + tol:
            self.next_time += self.interval
        todo = self.due(sim.time)
        if todo == 0:
            return
        x, r = self.place(sim, todo)
        self.owed = todo - x.shape[0]
        if x.shape[0]:
            sim.add_particles(x, r, self.material,
                              velocities=np.broadcast_to(self.velocity, x.shape).copy())
            self.inserted += x.shape[0]

    def place(self, sim, todo: int) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``todo`` non-overlapping positions [m] and radii [m] in the region."""
        st = sim.state
        lo, hi = self.region.bounds()
        reach = 2.0 * max(self.radius_max, float(st.radius.max()) if st.n else 0.0)
        near = np.all((st.x >= lo - reach) & (st.x <= hi + reach), axis=1) if st.n else []
        old_x = st.x[near] if st.n else np.zeros((0, 3))
        old_r = st.radius[near] if st.n else np.zeros(0)
        tree = cKDTree(old_x) if old_x.shape[0] else None
        old_rmax = float(old_r.max()) if old_r.size else 0.0
        placed_x, placed_r = [], []
        n_try = todo * self.max_attempts
        radii = self.rng.uniform(self.radius_min, self.radius_max, n_try)
        cand = self.region.sample(self.rng, n_try)
        inside = self.region.contains(cand, radii)
        for w in sim.walls:
            inside &= w.overlap(cand, radii) <= 0.0
        for k in np.flatnonzero(inside):
            c, rc = cand[k], radii[k]
            if tree is not None:
                hits = tree.query_ball_point(c, rc + old_rmax)
                if hits and np.any(np.linalg.norm(old_x[hits] - c, axis=1) < rc + old_r[hits]):
                    continue
            if placed_x:
                px = np.asarray(placed_x)
                if np.any(np.linalg.norm(px - c, axis=1) < rc + np.asarray(placed_r)):
                    continue
            placed_x.append(c)
            placed_r.append(rc)
            if len(placed_x) == todo:
                break
        return np.asarray(placed_x).reshape(-1, 3), np.asarray(placed_r)

    def diagnostics(self) -> dict[str, float]:
        return {f"inserted_{self.name}": self.inserted}

    def state_dict(self) -> dict:
        return {"inserted": self.inserted, "next_time": self.next_time,
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, d: dict) -> None:
        self.inserted = int(d["inserted"])
        self.next_time = float(d["next_time"])
        self.rng.bit_generator.state = d["rng"]
