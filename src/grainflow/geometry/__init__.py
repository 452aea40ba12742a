"""Domain box (periodic or bounded per axis), walls, and particle sources."""

from .domain import Domain
from .walls import PlaneWall, RevolvedWall

__all__ = ["Domain", "PlaneWall", "RevolvedWall"]
