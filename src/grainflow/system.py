"""The System: the data of a DEM simulation, and nothing that acts on it.

Particle state (:class:`~grainflow.state.ParticleState`), the neighbour list (whose layout the
backend chooses), the domain, the materials and contact model with their parameter tables, the
analytic walls with their kernel rows and the mesh walls, and gravity. Integrators and the
backend read and write its arrays; only :class:`~grainflow.simulation.Simulation` commits a
step into it.

Version counter: :attr:`System.version` increases whenever particle data changes (a committed
step, insertion, removal, a permutation, a restored checkpoint). An object that caches
something computed from the particle data (the adaptive scheme's reused force, its spring
rates) keys the cache on the version instead of on array identity.
"""

from __future__ import annotations

import numpy as np


class System:
    """Data of a simulation. Attributes: ``domain``, ``materials``, ``contacts``
    (:class:`~grainflow.materials.ContactModel`), ``pp_table`` / ``pw_table`` (pair parameter
    tables), ``gravity`` [m/s^2], ``walls`` (analytic walls, in kernel-row order),
    ``wall_rows`` (n_walls, WALL_ROW), ``meshes`` (mesh walls), ``mesh_moving`` (per mesh:
    moving this step), ``walls_moving`` (any wall or mesh moving this step), ``state``,
    ``neighbors``, ``version``; ``watch_planes`` ((k, 7): the hooks' watch planes as the
    post-step scan reads them, :class:`~grainflow.simulation.Hook`); ``t_collision`` [s] (shortest
    collision time of the pairs present), ``dt_default`` [s] (the default fixed step) and
    ``step_horizon`` [s] (how far ahead of the current time the coming step may end before a
    hook must act: inf when no hook waits, 0 when a hook must see every step; steps longer
    than the fixed step, :mod:`grainflow.integrators.free_flight`, respect it), kept current
    by the Simulation."""

    def __init__(self, domain, materials, contacts, gravity, walls, meshes, wall_rows, state,
                 neighbors):
        self.domain = domain
        self.materials = materials
        self.contacts = contacts
        self.pp_table, self.pw_table = contacts.tables(materials)
        self.gravity = np.ascontiguousarray(gravity, dtype=np.float64).reshape(3)
        self.walls = walls
        self.wall_rows = wall_rows
        self.meshes = meshes
        self.mesh_moving = [False] * len(meshes)
        self.walls_moving = False
        self.wall_reach = np.full(0, -1, dtype=np.int64)
        self.watch_planes = np.zeros((0, 7))
        """Per particle, the bit mask of the walls it may touch until the next rebuild
        (``forces.walls.walls_within_reach``; -1: all), kept current by the backend."""
        self.state = state
        self.neighbors = neighbors
        self.version = 0
        self.t_collision: float | None = None
        self.dt_default: float | None = None
        self.step_horizon: float = 0.0

    def touch(self) -> None:
        """Record that particle data changed (bumps :attr:`version`)."""
        self.version += 1
