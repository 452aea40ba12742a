"""Regions of space used by particle sources and outlets: an axis-aligned box, or a finite
cylinder of any orientation. Each can test whether spheres lie wholly inside it, sample
uniform random points in it, and report its volume and bounding box."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoxRegion:
    """The box [lo, hi] [m]."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self):
        if not all(h > l for l, h in zip(self.lo, self.hi)):
            raise ValueError(f"box region: hi must be > lo on every axis, got lo = {self.lo}, "
                             f"hi = {self.hi}")

    @property
    def volume(self) -> float:
        return float(np.prod(np.subtract(self.hi, self.lo)))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.lo, float), np.asarray(self.hi, float)

    def contains(self, x: np.ndarray, radius=0.0) -> np.ndarray:
        """True where the sphere of ``radius`` [m] at ``x`` (n, 3) [m] is wholly inside."""
        r = np.asarray(radius, float).reshape(-1, 1) if np.ndim(radius) else radius
        return np.all((x - r >= np.asarray(self.lo)) & (x + r <= np.asarray(self.hi)), axis=1)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        lo, hi = self.bounds()
        return lo + rng.random((n, 3)) * (hi - lo)


@dataclass(frozen=True)
class CylinderRegion:
    """The solid cylinder of ``radius`` [m] from ``base`` [m] to base + length * axis."""

    base: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float
    length: float

    def __post_init__(self):
        u = np.asarray(self.axis, float)
        norm = float(np.linalg.norm(u)) if u.shape == (3,) else 0.0
        if not norm > 0:
            raise ValueError(f"cylinder region: axis must be a non-zero 3-vector, got {self.axis}")
        object.__setattr__(self, "axis", tuple(u / norm))
        if not (self.radius > 0 and self.length > 0):
            raise ValueError(f"cylinder region: radius and length must be > 0 m, got "
                             f"{self.radius}, {self.length}")

    @property
    def volume(self) -> float:
        return math.pi * self.radius ** 2 * self.length

    def _coords(self, x):
        d = np.asarray(x, float) - np.asarray(self.base)
        t = d @ np.asarray(self.axis)
        rho = np.sqrt(np.maximum((d * d).sum(1) - t * t, 0.0))
        return t, rho

    def contains(self, x: np.ndarray, radius=0.0) -> np.ndarray:
        """True where the sphere of ``radius`` [m] at ``x`` (n, 3) [m] is wholly inside."""
        t, rho = self._coords(x)
        r = np.asarray(radius, float)
        return (t - r >= 0) & (t + r <= self.length) & (rho + r <= self.radius)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = np.asarray(self.base, float)
        u = np.asarray(self.axis)
        ends = np.stack([b, b + self.length * u])
        ext = self.radius * np.sqrt(np.maximum(1.0 - u * u, 0.0))
        return ends.min(0) - ext, ends.max(0) + ext

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        u = np.asarray(self.axis)
        e1 = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 0.5:
            e1 = np.cross(u, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        rho = self.radius * np.sqrt(rng.random(n))
        phi = 2 * np.pi * rng.random(n)
        t = self.length * rng.random(n)
        return (np.asarray(self.base) + t[:, None] * u
                + (rho * np.cos(phi))[:, None] * e1 + (rho * np.sin(phi))[:, None] * e2)


def lattice_in_region(region, radius: float, solid_fraction: float | None = None,
                      spacing: float | None = None) -> np.ndarray:
    """Centres [m] of a simple cubic lattice filling ``region`` with spheres of ``radius`` [m]
    wholly inside it. Give the pitch ``spacing`` [m] (>= 2 radius) or the target
    ``solid_fraction`` of the lattice (<= pi/6 = 0.5236, the touching simple cubic lattice):
    spacing = 2 radius (pi / (6 phi))^(1/3)."""
    if (spacing is None) == (solid_fraction is None):
        raise ValueError("lattice: give exactly one of spacing or solid_fraction")
    if solid_fraction is not None:
        if not 0 < solid_fraction <= math.pi / 6:
            raise ValueError(f"lattice solid_fraction must be in (0, pi/6 = 0.5236], got "
                             f"{solid_fraction}")
        spacing = 2 * radius * (math.pi / (6 * solid_fraction)) ** (1 / 3)
    if spacing < 2 * radius * (1 - 1e-12):
        raise ValueError(f"lattice spacing {spacing} m is below the diameter {2 * radius} m")
    lo, hi = region.bounds()
    axes = [np.arange(lo[a] + radius, hi[a] - radius + 1e-9 * spacing, spacing)
            for a in range(3)]
    if any(len(ax) == 0 for ax in axes):
        return np.zeros((0, 3))
    g = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([c.ravel() for c in g], axis=1)
    return pts[region.contains(pts, radius)]
