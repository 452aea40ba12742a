"""CPU launchers for triangle-mesh walls (:mod:`grainflow.geometry.mesh`).

The particles a pass visits (``idx``: every particle, or a multirate scheme's active set) are
cut into ``nchunks`` equal ranges (as in the particle passes of ``backends.cpu.launchers``);
each particle writes only its own force row and history row, so the loop is race-free and
deterministic. The per-particle work is :func:`mesh_body.mesh_particle`;
:func:`mesh_gaps` measures each particle's distance to a mesh (the multirate scheme's
active set).
"""

import numpy as np
from numba import prange

from ...jit import cpu_chunk, cpu_launcher, cpu_serial
from ...kernels.mesh_body import (N_SCRATCH_FLOAT, N_SCRATCH_INT, closest_point_triangle,
                                  mesh_cell, mesh_particle)

MESH_STAT_CONTACTS = 0
MESH_STAT_MAX_OVERLAP = 1
MESH_STAT_ENERGY = 2
MESH_STAT_OVERFLOW = 3
MESH_N_STATS = 4


@cpu_chunk
def mesh_chunk(c, step, idx, x, v, omega, radius, mass, ptype, wall_table, model,
               material_index, mesh_velocity, tri_xyz, tri_features, edge_vertices,
               grid_origin, grid_cell, grid_shape, cell_start, cell_triangles, max_per_cell,
               hist_in, hist_out, dt, force_acc, stats, cand_i, cand_f):
    """Chunk c of :func:`mesh_forces`: the particles ``idx[c step .. min(n, (c + 1) step) -
    1]``, with the chunk's candidate scratch ``cand_i``, ``cand_f``."""
    n = idx.shape[0]
    ux = mesh_velocity[0]
    uy = mesh_velocity[1]
    uz = mesh_velocity[2]
    contacts = 0
    max_ratio = 0.0
    energy = 0.0
    overflow = 0
    for k in range(c * step, min(n, (c + 1) * step)):
        i = idx[k]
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
def mesh_forces(idx, nchunks, x, v, omega, radius, mass, ptype, wall_table, model,
                material_index, mesh_velocity, tri_xyz, tri_features, edge_vertices,
                grid_origin, grid_cell, grid_shape, cell_start, cell_triangles, max_per_cell,
                hist_in, hist_out, dt, force_acc, stats):
    """Add the mesh force [N] and torque [N m] of each particle i of ``idx`` (int64
    indices: every particle, or a multirate scheme's active set) to ``force_acc[i, 0:6]``.

    ``tri_xyz`` ... ``max_per_cell`` are the fields of ``MeshWall.kernel_arrays`` in order.
    ``hist_in`` / ``hist_out`` (>= n, MESH_SLOTS, 4): springs before / after this step
    (``hist_out[i]`` is written completely for every i of ``idx``, the other rows and
    ``hist_in`` never). ``stats[c]`` (nchunks,
    MESH_N_STATS) receives (mesh contacts, max overlap / diameter, elastic energy [J], slot
    overflow count); the caller raises on overflow.
    """
    n = idx.shape[0]
    step = (n + nchunks - 1) // nchunks
    cap = max(max_per_cell, 1)
    for c in prange(nchunks):
        cand_i = np.empty((cap, N_SCRATCH_INT), dtype=np.int64)
        cand_f = np.empty((cap, N_SCRATCH_FLOAT), dtype=np.float64)
        mesh_chunk(np.int64(c), step, idx, x, v, omega, radius, mass, ptype, wall_table, model,
                   material_index, mesh_velocity, tri_xyz, tri_features, edge_vertices,
                   grid_origin, grid_cell, grid_shape, cell_start, cell_triangles,
                   max_per_cell, hist_in, hist_out, dt, force_acc, stats, cand_i, cand_f)


@cpu_chunk
def mesh_gap_chunk(c, step, n, x, radius, tri_xyz, grid_origin, grid_cell, grid_shape,
                   cell_start, cell_triangles, out):
    """Chunk c of :func:`mesh_gaps`: particles c step .. min(n, (c + 1) step) - 1."""
    for i in range(c * step, min(n, (c + 1) * step)):
        px = x[i, 0]
        py = x[i, 1]
        pz = x[i, 2]
        best = np.inf
        cell = mesh_cell(px, py, pz, grid_origin, grid_cell, grid_shape)
        if cell >= 0:
            for k in range(cell_start[cell], cell_start[cell + 1]):
                t = cell_triangles[k]
                qx, qy, qz, _ = closest_point_triangle(
                    px, py, pz, tri_xyz[t, 0, 0], tri_xyz[t, 0, 1], tri_xyz[t, 0, 2],
                    tri_xyz[t, 1, 0], tri_xyz[t, 1, 1], tri_xyz[t, 1, 2],
                    tri_xyz[t, 2, 0], tri_xyz[t, 2, 1], tri_xyz[t, 2, 2])
                d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                best = min(best, d2)
        gap = np.sqrt(best) - radius[i]
        if gap < out[i]:
            out[i] = gap


@cpu_launcher
def mesh_gaps(n, nchunks, x, radius, tri_xyz, grid_origin, grid_cell, grid_shape, cell_start,
              cell_triangles, out):
    """Lower ``out[i]`` [m] to particle i's gap to the mesh (distance from its centre to the
    nearest triangle, less its radius; negative: it touches) where that is smaller, for the
    triangles its grid cell lists (every triangle within the grid's registration distance,
    :meth:`~grainflow.geometry.mesh.MeshWall.kernel_arrays`; none listed: inf). Over several
    meshes, called once per mesh with ``out`` starting at inf: the smallest gap."""
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        mesh_gap_chunk(np.int64(c), step, n, x, radius, tri_xyz, grid_origin, grid_cell,
                       grid_shape, cell_start, cell_triangles, out)


@cpu_serial
def mesh_candidate_counts(x, n, grid_origin, grid_cell, grid_shape, cell_start):
    """Number of triangles each particle examines (the length of its cell's list) [-]."""
    out = np.zeros(n, dtype=np.int64)
    for i in range(n):
        c = mesh_cell(x[i, 0], x[i, 1], x[i, 2], grid_origin, grid_cell, grid_shape)
        if c >= 0:
            out[i] = cell_start[c + 1] - cell_start[c]
    return out
