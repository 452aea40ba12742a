"""Triangle-mesh walls (STL; :class:`grainflow.geometry.mesh.MeshWall`) as a force term.

Pair stage: the backend runs the mesh pass after the pair pass, into the pair buffers, so the
fused particle pass sums mesh loads with the contacts (every integrator sees them at the state
it evaluates). The springs are keyed contact slots, the per-particle field ``mesh_history``
(MESH_SLOTS slots per mesh, each (feature key, spring[3]); key -1 empty), registered by this
term only when a simulation has meshes.
"""

from __future__ import annotations

import numpy as np

from ..kernels.mesh_body import MESH_SLOTS
from ..state import FieldSpec

MESH_HISTORY_FIELD = FieldSpec(
    "mesh_history", np.float64, ("n_mesh_slots", 4), -1.0, unit="m",
    doc="mesh contact slots: (feature key, tangential spring[3]); key -1 = empty")


class MeshWallsTerm:
    """Contacts with the system's mesh walls (``system.meshes``); pair stage."""

    name = "meshes"
    stage = "pair"
    fields = (MESH_HISTORY_FIELD,)
    slots_per_mesh = MESH_SLOTS


class MeshPosition:
    """Checkpoint adapter: the position of a (possibly moving) mesh wall."""

    def __init__(self, mesh):
        self.mesh = mesh

    def state_dict(self) -> dict:
        return {"first_vertex": [float(c) for c in self.mesh.vertices[0]]}

    def load_state_dict(self, d: dict) -> None:
        self.mesh.translate(np.asarray(d["first_vertex"]) - self.mesh.vertices[0])
