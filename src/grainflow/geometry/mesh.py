"""Triangle-mesh walls (STL): welded topology and a uniform-grid index for the contact kernel.

A :class:`MeshWall` is a rigid, two-sided triangulated surface. Its vertices are welded on
construction so that neighbouring triangles share edge and vertex ids; the contact kernel
(:mod:`grainflow.kernels.mesh_body`) needs these ids to apply each face, edge or vertex
contact once (no double force across a shared edge). :meth:`MeshWall.kernel_arrays` returns
the flat arrays of :class:`MeshArrays`, including a uniform grid over the triangles' bounding
boxes expanded by the search distance, so a particle examines only the triangles registered
in its own cell.

The closest-point routine follows Ericson, *Real-Time Collision Detection* (2005), 5.1.5.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..jit import cpu_serial

WELD_TOLERANCE = 1e-9
"""Vertices closer than this fraction of the bounding-box diagonal are merged [-]."""
SLIVER_TOLERANCE = 1e-12
"""A triangle whose height is below this fraction of its longest edge is degenerate [-]."""


class MeshArrays(NamedTuple):
    """The arrays the mesh contact kernel reads, in the launcher's argument order.

    tri_xyz (nt, 3, 3) [m]: corner coordinates of each triangle;
    tri_features (nt, 6) int64: global edge ids of edges 0..2 (edge k joins corner k and
    corner (k+1) % 3), then global vertex ids of corners 0..2;
    edge_vertices (ne, 2) int64: the two vertex ids of each edge;
    grid_origin (3,) [m], grid_cell [m], grid_shape (3,) int64: the uniform grid (cell
    (c0, c1, c2) has flat index (c2 * shape[1] + c1) * shape[0] + c0);
    cell_start (ncells + 1,) int64 and cell_triangles int64: CSR lists, the triangles of cell
    c are cell_triangles[cell_start[c]:cell_start[c + 1]] in increasing order;
    max_per_cell: the longest list (sizes the kernel's per-particle scratch).
    """

    tri_xyz: np.ndarray
    tri_features: np.ndarray
    edge_vertices: np.ndarray
    grid_origin: np.ndarray
    grid_cell: float
    grid_shape: np.ndarray
    cell_start: np.ndarray
    cell_triangles: np.ndarray
    max_per_cell: int


def _weld(vertices: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Weld vertices within ``tol`` [m] of each other (transitively).

    Returns (label per vertex, index of the first vertex of each label): labels are numbered
    in order of first occurrence, and each welded vertex takes its first member's point.
    """
    nv = vertices.shape[0]
    if tol > 0.0 and nv > 1:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        pairs = cKDTree(vertices).query_pairs(tol, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(nv, nv))
        _, comp = connected_components(graph, directed=False)
    else:
        _, comp = np.unique(vertices, axis=0, return_inverse=True)
        comp = comp.reshape(-1)
    _, first = np.unique(comp, return_index=True)     # first member of each component
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[comp], np.sort(first)


@cpu_serial
def _fill_cells(i_lo, i_hi, shape):
    """CSR lists of the triangles whose cell box [i_lo[t], i_hi[t]] covers each cell."""
    ncells = shape[0] * shape[1] * shape[2]
    nt = i_lo.shape[0]
    start = np.zeros(ncells + 1, dtype=np.int64)
    for t in range(nt):
        for c2 in range(i_lo[t, 2], i_hi[t, 2] + 1):
            for c1 in range(i_lo[t, 1], i_hi[t, 1] + 1):
                for c0 in range(i_lo[t, 0], i_hi[t, 0] + 1):
                    start[(c2 * shape[1] + c1) * shape[0] + c0 + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    tris = np.empty(start[ncells], dtype=np.int64)
    for t in range(nt):
        for c2 in range(i_lo[t, 2], i_hi[t, 2] + 1):
            for c1 in range(i_lo[t, 1], i_hi[t, 1] + 1):
                for c0 in range(i_lo[t, 0], i_hi[t, 0] + 1):
                    c = (c2 * shape[1] + c1) * shape[0] + c0
                    tris[fill[c]] = t
                    fill[c] += 1
    return start, tris


@dataclass(eq=False)
class MeshWall:
    """A rigid triangulated wall: ``vertices`` (nv, 3) [m], ``triangles`` (nt, 3) int64 corner
    indices, ``material`` (a wall material of the contact model), ``velocity`` (3,) [m/s] of
    its rigid translation from ``motion_start`` [s] on, ``name``.

    On construction the input is validated (finite vertices, indices in range, no
    zero-area triangle: ValueError naming the triangle), coincident vertices are welded
    (within 1e-9 x the bounding-box diagonal), unreferenced vertices are dropped and
    duplicated triangles are removed with a warning. ``edges`` (ne, 2) and
    ``triangle_edges`` (nt, 3) give the shared-edge topology.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    material: str = "wall"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""
    motion_start: float = 0.0
    """Time [s] from which the mesh moves with ``velocity`` (at rest before)."""
    edges: np.ndarray = field(init=False, repr=False)
    triangle_edges: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        label = f"mesh wall '{self.name}'" if self.name else "mesh wall"
        v = np.array(self.vertices, dtype=np.float64)
        tri = np.asarray(self.triangles)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
            raise ValueError(f"{label}: vertices must be a non-empty (nv, 3) array, "
                             f"got shape {v.shape}")
        if tri.ndim != 2 or tri.shape[1] != 3 or tri.shape[0] == 0:
            raise ValueError(f"{label}: triangles must be a non-empty (nt, 3) array, "
                             f"got shape {tri.shape}")
        if not np.issubdtype(tri.dtype, np.integer):
            raise ValueError(f"{label}: triangles must hold integer vertex indices")
        tri = tri.astype(np.int64)
        bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
        if bad.size:
            raise ValueError(f"{label}: vertex {bad[0]} is not finite: {v[bad[0]].tolist()}")
        bad = np.flatnonzero(((tri < 0) | (tri >= v.shape[0])).any(axis=1))
        if bad.size:
            raise ValueError(f"{label}: triangle {bad[0]} has vertex indices "
                             f"{tri[bad[0]].tolist()} outside [0, {v.shape[0] - 1}]")
        vel = np.asarray(self.velocity, dtype=np.float64)
        if vel.shape != (3,) or not np.isfinite(vel).all():
            raise ValueError(f"{label}: velocity must be a finite 3-vector, "
                             f"got {self.velocity!r}")
        diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
        label_of, first = _weld(v, WELD_TOLERANCE * diag)
        v = v[first]
        tri = label_of[tri]
        self._check_degenerate(label, tri, v[tri])
        used, tri = np.unique(tri, return_inverse=True)      # drop unreferenced vertices
        v = v[used]
        tri = tri.reshape(-1, 3).astype(np.int64)
        key = np.sort(tri, axis=1)
        _, first = np.unique(key, axis=0, return_index=True)
        if len(first) < len(tri):
            keep = np.sort(first)
            dup = np.setdiff1d(np.arange(len(tri)), keep)
            warnings.warn(f"{label}: removed {len(dup)} duplicated triangle(s), first "
                          f"{dup[0]}", stacklevel=2)
            tri = tri[keep]
        self.vertices = v
        self.triangles = tri
        self.velocity = tuple(float(u) for u in vel)
        pairs = np.sort(np.stack([tri, np.roll(tri, -1, axis=1)], axis=2), axis=2)
        self.edges, inv = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
        self.edges = self.edges.astype(np.int64)
        self.triangle_edges = inv.reshape(-1, 3).astype(np.int64)
        self._arrays: MeshArrays | None = None
        self._cell_size: float | None = None

    # -- construction helpers ------------------------------------------------------------
    @staticmethod
    def _check_degenerate(label: str, tri: np.ndarray, corners: np.ndarray) -> None:
        a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
        twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        longest = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                                   np.linalg.norm(a - c, axis=1)]), axis=0)
        repeated = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
        bad = np.flatnonzero(repeated | ~(twice_area > SLIVER_TOLERANCE * longest * longest))
        if bad.size:
            t = bad[0]
            raise ValueError(f"{label}: triangle {t} is degenerate (zero area), corners "
                             f"{corners[t].tolist()}")

    @classmethod
    def from_stl(cls, path, material: str = "wall", velocity=(0.0, 0.0, 0.0),
                 scale: float = 1.0, name: str = "", motion_start: float = 0.0) -> MeshWall:
        """Read a binary or ASCII STL file (numpy-stl); coordinates are multiplied by
        ``scale`` (e.g. 1e-3 for a file in mm) to give [m]. Raises ValueError naming the path
        and the reason when the file is missing, unreadable, empty or invalid."""
        p = Path(path)
        if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"STL file '{p}': scale must be a finite number > 0, got {scale!r}")
        if not p.is_file():
            raise ValueError(f"STL file '{p}': no such file")
        try:
            from stl import mesh as stl_mesh

            data = stl_mesh.Mesh.from_file(str(p))
            vectors = np.asarray(data.vectors, dtype=np.float64).reshape(-1, 3, 3)
        except Exception as exc:  # numpy-stl raises assorted errors on corrupt files
            raise ValueError(f"STL file '{p}': could not be read as STL ({exc})") from exc
        if vectors.shape[0] == 0:
            raise ValueError(f"STL file '{p}': contains no triangles")
        nt = vectors.shape[0]
        try:
            return cls(vectors.reshape(-1, 3) * scale,
                       np.arange(3 * nt, dtype=np.int64).reshape(nt, 3), material=material,
                       velocity=velocity, name=name or p.stem, motion_start=motion_start)
        except ValueError as exc:
            raise ValueError(f"STL file '{p}': {exc}") from exc

    # -- queries ---------------------------------------------------------------------------
    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    def surface_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(points (nv, 3) [m], triangles (nt, 3) int64) for VTK output (copies)."""
        return self.vertices.copy(), self.triangles.copy()

    def surface(self, lo=None, hi=None) -> tuple[np.ndarray, np.ndarray]:
        """Same as :meth:`surface_mesh` (the walls' common output interface)."""
        return self.surface_mesh()

    def translate(self, displacement) -> None:
        """Move the mesh rigidly by ``displacement`` (3,) [m]: vertices, and in place the
        cached kernel arrays (triangle corners and grid origin; the cell lists stay valid)."""
        d = np.asarray(displacement, dtype=np.float64)
        if d.shape != (3,) or not np.isfinite(d).all():
            raise ValueError(f"translate: displacement must be a finite 3-vector, got "
                             f"{displacement!r}")
        self.vertices += d
        if self._arrays is not None:
            self._arrays.tri_xyz[...] += d
            self._arrays.grid_origin[...] += d

    def kernel_arrays(self, cell_size: float) -> MeshArrays:
        """The kernel's arrays for a search distance ``cell_size`` [m] (>= the largest particle
        radius, plus a skin if the mesh moves between calls). Each triangle is registered in
        every grid cell its bounding box, expanded by ``cell_size``, touches; the grid is
        coarsened so that it has at most 4 nt + 1e6 cells and 32 nt + 4e6 registrations.
        Cached: the same object is returned (and kept current by :meth:`translate`) while
        ``cell_size`` does not change."""
        if not (math.isfinite(cell_size) and cell_size > 0):
            raise ValueError(f"kernel_arrays: cell_size must be a finite number > 0 m, "
                             f"got {cell_size!r}")
        if self._arrays is not None and self._cell_size == cell_size:
            return self._arrays
        nt = self.n_triangles
        tri_xyz = np.ascontiguousarray(self.vertices[self.triangles])
        features = np.ascontiguousarray(np.concatenate([self.triangle_edges, self.triangles],
                                                       axis=1), dtype=np.int64)
        pad = cell_size * (1.0 + 1e-6)
        lo = tri_xyz.min(axis=1) - pad
        hi = tri_xyz.max(axis=1) + pad
        origin = lo.min(axis=0)
        extent = hi.max(axis=0) - origin
        max_cells = 4 * nt + 10 ** 6
        max_registrations = 32 * nt + 4 * 10 ** 6
        h = float(cell_size)
        while float(np.prod(np.maximum(1.0, np.ceil(extent / h)))) > max_cells:
            h *= 2.0 if float(np.prod(np.maximum(1.0, np.ceil(extent / h)))) > 8 * max_cells \
                else 1.25
        while True:
            shape = np.maximum(1, np.ceil(extent / h)).astype(np.int64)
            i_lo = np.clip(np.floor((lo - origin) / h), 0, shape - 1).astype(np.int64)
            i_hi = np.clip(np.floor((hi - origin) / h), 0, shape - 1).astype(np.int64)
            if int(np.prod(i_hi - i_lo + 1, axis=1).sum()) <= max_registrations:
                break
            h *= 1.25
        start, tris = _fill_cells(i_lo, i_hi, shape)
        self._arrays = MeshArrays(tri_xyz, features, np.ascontiguousarray(self.edges),
                                  origin, h, shape, start, tris, int(np.max(np.diff(start))))
        self._cell_size = cell_size
        return self._arrays
