"""Force terms: each declares the per-particle fields it needs and a scalar body; the backend
sums every term inside the same fused particle pass (particle stage) or runs it as its own pass
into the pair buffers before that pass (pair stage: contacts with mesh walls).

Terms: :class:`GravityTerm`, :class:`AnalyticWallsTerm` (planes, cylinders, cones, disks),
:class:`MeshWallsTerm` (STL meshes). The particle-stage registration is
:mod:`grainflow.forces.registry`.
"""

from .gravity import GravityTerm
from .mesh import MeshWallsTerm
from .walls import AnalyticWallsTerm


def terms_for(system) -> list:
    """The force terms of a system: gravity, its analytic walls, and its meshes if it has any."""
    terms = [GravityTerm(system.gravity), AnalyticWallsTerm()]
    if system.meshes:
        terms.append(MeshWallsTerm())
    return terms


__all__ = ["AnalyticWallsTerm", "GravityTerm", "MeshWallsTerm", "terms_for"]
