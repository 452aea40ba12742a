"""CPU launcher for triangle-mesh walls (:mod:`grainflow.geometry.mesh`).

Particles are cut into ``nchunks`` equal index ranges (as in the particle passes of ``backends.cpu.launchers``);
each particle writes only its own force row and history row, so the loop is race-free and
deterministic. The per-particle work is :func:`mesh_body.mesh_particle`.
"""

import numpy as np
from numba import prange

from ...jit import cpu_chunk, cpu_launcher, cpu_serial
from ...kernels.mesh_body import N_SCRATCH_FLOAT, N_SCRATCH_INT, mesh_cell, mesh_particle

MESH_STAT_CONTACTS = 0
MESH_STAT_MAX_OVERLAP = 1
MESH_STAT_ENERGY = 2
MESH_STAT_OVERFLOW = 3
MESH_N_STATS = 4


@cpu_chunk
def mesh_chunk(c, step, n, x, v, omega, radius, mass, ptype, wall_table, model, material_index,
               mesh_velocity, tri_xyz, tri_features, edge_vertices, grid_origin, grid_cell,
               grid_shape, cell_start, cell_triangles, max_per_cell, hist_in, hist_out, dt,
               force_acc, stats, cand_i, cand_f):
    """Chunk c of :func:`mesh_forces`: particles c step .. min(n, (c + 1) step) - 1, with the
    chunk's candidate scratch ``cand_i``, ``cand_f``."""
    ux = mesh_velocity[0]
    uy = mesh_velocity[1]
    uz = mesh_velocity[2]
    contacts = 0
    max_ratio = 0.0
    energy = 0.0
    overflow = 0
    for i in range(c * step, min(n, (c + 1) * step)):
        (fx, fy, fz, tx, ty, tz, nc, ratio, e,
         over) = mesh_particle(i, x, v, omega, radius, mass,
                               wall_table[ptype[i], material_index], model, ux, uy, uz,
                               tri_xyz, tri_features, edge_vertices, grid_origin,
                               grid_cell, grid_shape, cell_start, cell_triangles,
                               hist_in, hist_out, dt, cand_i, cand_f)
        if nc > 0:
            force_acc[i, 0] += fx
            force_acc[i, 1] += fy
            force_acc[i, 2] += fz
            force_acc[i, 3] += tx
            force_acc[i, 4] += ty
            force_acc[i, 5] += tz
        contacts += nc
        if ratio > max_ratio:
            max_ratio = ratio
        energy += e
        overflow += over
    stats[c, MESH_STAT_CONTACTS] = contacts
    stats[c, MESH_STAT_MAX_OVERLAP] = max_ratio
    stats[c, MESH_STAT_ENERGY] = energy
    stats[c, MESH_STAT_OVERFLOW] = overflow


@cpu_launcher
def mesh_forces(n, nchunks, x, v, omega, radius, mass, ptype, wall_table, model,
                material_index, mesh_velocity, tri_xyz, tri_features, edge_vertices,
                grid_origin, grid_cell, grid_shape, cell_start, cell_triangles, max_per_cell,
                hist_in, hist_out, dt, force_acc, stats):
    """Add each particle's mesh force [N] and torque [N m] to ``force_acc[i, 0:6]``.

    ``tri_xyz`` ... ``max_per_cell`` are the fields of ``MeshWall.kernel_arrays`` in order.
    ``hist_in`` / ``hist_out`` (>= n, MESH_SLOTS, 4): springs before / after this step
    (``hist_out[i]`` is written completely, ``hist_in`` never). ``stats[c]`` (nchunks,
    MESH_N_STATS) receives (mesh contacts, max overlap / diameter, elastic energy [J], slot
    overflow count); the caller raises on overflow.
    """
    step = (n + nchunks - 1) // nchunks
    cap = max(max_per_cell, 1)
    for c in prange(nchunks):
        cand_i = np.empty((cap, N_SCRATCH_INT), dtype=np.int64)
        cand_f = np.empty((cap, N_SCRATCH_FLOAT), dtype=np.float64)
        mesh_chunk(np.int64(c), step, n, x, v, omega, radius, mass, ptype, wall_table, model,
                   material_index, mesh_velocity, tri_xyz, tri_features, edge_vertices,
                   grid_origin, grid_cell, grid_shape, cell_start, cell_triangles,
                   max_per_cell, hist_in, hist_out, dt, force_acc, stats, cand_i, cand_f)


@cpu_serial
def mesh_candidate_counts(x, n, grid_origin, grid_cell, grid_shape, cell_start):
    """Number of triangles each particle examines (the length of its cell's list) [-]."""
    out = np.zeros(n, dtype=np.int64)
    for i in range(n):
        c = mesh_cell(x[i, 0], x[i, 1], x[i, 2], grid_origin, grid_cell, grid_shape)
        if c >= 0:
            out[i] = cell_start[c + 1] - cell_start[c]
    return out
