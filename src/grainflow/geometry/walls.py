"""Infinite plane walls (any orientation) with their own contact history."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WALL_ROW = 10
"""Kernel layout of one wall: point[3] [m], unit normal[3], velocity[3] [m/s], material index."""


@dataclass
class PlaneWall:
    """Plane through ``point`` [m] with ``normal`` pointing into the domain (normalised here).
    ``velocity`` [m/s] moves the wall rigidly (the point advances each step); ``material`` names
    a wall material of the contact model."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    material: str = "wall"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""

    def __post_init__(self):
        n = np.asarray(self.normal, dtype=float)
        norm = float(np.linalg.norm(n))
        if n.shape != (3,) or not norm > 0 or not np.isfinite(norm):
            raise ValueError(f"wall normal must be a non-zero 3-vector, got {self.normal}")
        self.normal = tuple(n / norm)
        self.point = tuple(float(p) for p in self.point)
        self.velocity = tuple(float(u) for u in self.velocity)

    def row(self, material_index: int) -> np.ndarray:
        return np.array([*self.point, *self.normal, *self.velocity, float(material_index)])


def box_walls(lo, hi, axes=(0, 1, 2), material: str = "wall") -> list[PlaneWall]:
    """The planes bounding the box [lo, hi] [m] on the given axes, normals pointing inwards."""
    walls = []
    for a in axes:
        n = [0.0, 0.0, 0.0]
        n[a] = 1.0
        walls.append(PlaneWall(tuple(lo), tuple(n), material, name=f"{'xyz'[a]}-lo"))
        n = [0.0, 0.0, 0.0]
        n[a] = -1.0
        walls.append(PlaneWall(tuple(hi), tuple(n), material, name=f"{'xyz'[a]}-hi"))
    return walls
