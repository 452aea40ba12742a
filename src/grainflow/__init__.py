"""grainflow: a discrete element method (DEM) simulator for granular flows."""

__version__ = "0.1.0"

from . import runtime

runtime.configure()         # before any parallel kernel is launched

from .geometry.domain import Domain
from .geometry.walls import PlaneWall, RevolvedWall, box_walls
from .materials import ContactModel, HertzMindlin, LinearSpringDashpot, Material
from .simulation import Simulation, SimulationError

__all__ = ["Domain", "PlaneWall", "RevolvedWall", "box_walls", "ContactModel", "HertzMindlin",
           "LinearSpringDashpot", "Material", "Simulation", "SimulationError", "__version__"]
