"""Force terms: each declares the per-particle fields it needs and a scalar body; the backend
sums every term inside the same fused particle pass (particle stage) or runs it as its own pass
into the pair buffers before that pass (pair stage: contacts with mesh walls).

Terms: :class:`GravityTerm`, :class:`AnalyticWallsTerm` (planes, cylinders, cones, disks),
:class:`MeshWallsTerm` (STL meshes), :class:`FluidForceTerm` (the gas of a CFD-DEM run). The particle-stage registration is
:mod:`grainflow.forces.registry`.
"""

from .fluid import FluidForceTerm
from .gravity import GravityTerm
from .mesh import MeshWallsTerm
from .walls import AnalyticWallsTerm


def terms_for(system, fluid: bool = False) -> list:
    """The force terms of a system: gravity, its analytic walls, its meshes if it has any,
    and the fluid force if it is coupled to a gas (``fluid``)."""
    terms = [GravityTerm(system.gravity), AnalyticWallsTerm()]
    if system.meshes:
        terms.append(MeshWallsTerm())
    if fluid:
        terms.append(FluidForceTerm())
    return terms


__all__ = ["AnalyticWallsTerm", "FluidForceTerm", "GravityTerm", "MeshWallsTerm", "terms_for"]
