"""VTK output for ParaView: particle frames (.vtu), their time collection (.pvd) and the walls.

Each :meth:`VtkWriter.write` writes ``particles_NNNNNN.vtu`` (NNNNNN: frame number), an XML
UnstructuredGrid of VTK_VERTEX cells at the particle centres [m] with point data ``velocity``
[m/s], ``omega`` [rad/s], ``radius`` [m], ``id``, ``type``, ``force`` [N] (3-vectors as
3-component arrays; zlib-compressed binary via meshio), then rewrites ``particles.pvd``
atomically, so a run killed at any moment leaves a collection that opens in ParaView.
Positions on periodic axes are wrapped into the box (the state itself is not changed).

The plane walls are written once, as ``walls.vtu``: each infinite plane is drawn as the polygon
where it cuts the domain box, split into triangles, with cell data ``wall`` (index) and
``normal``. If a wall moves, ``walls_NNNNNN.vtu`` is written with every frame as well, collected
in ``walls.pvd``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import meshio
import numpy as np

from ..geometry.clipping import plane_box_polygon  # noqa: F401 - re-exported
from ..landing import landing_tolerance

FIELD_SOURCES = {"velocity": "v", "omega": "omega", "radius": "radius", "id": "id",
                 "type": "type", "force": "force"}
"""Point-data name -> particle field; any other particle field name may be asked for as is."""

DEFAULT_FIELDS = ("velocity", "omega", "radius", "id", "type", "force")


def walls_mesh(walls, lo, hi) -> meshio.Mesh:
    """Triangle mesh of the walls: planes clipped to the box [lo, hi] [m], surfaces of
    revolution as 48-sided polygons, meshes as they are; cell data ``wall`` (index) and
    ``normal`` (the plane normal, or the axis of a surface of revolution)."""
    points, tris, index, normals = [], [], [], []
    for k, w in enumerate(walls):
        pts, tri = w.surface(lo, hi)
        if tri.shape[0] == 0:
            continue
        base = sum(len(p) for p in points)
        points.append(pts)
        for t in tri:
            tris.append([base + int(t[0]), base + int(t[1]), base + int(t[2])])
            index.append(k)
            normals.append(getattr(w, "normal", (0.0, 0.0, 0.0)))
    pts = np.concatenate(points) if points else np.zeros((0, 3))
    cells = [("triangle", np.array(tris, dtype=np.int64).reshape(-1, 3))]
    return meshio.Mesh(pts, cells, cell_data={
        "wall": [np.array(index, dtype=np.int32)],
        "normal": [np.array(normals, dtype=np.float64).reshape(-1, 3)]})


_VTK_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
              np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32",
              np.dtype(np.uint8): "UInt8"}


def _write_empty_vtu(path: str, mesh: meshio.Mesh) -> None:
    """A valid UnstructuredGrid with no points (meshio's compressed writer cannot do that),
    keeping the point-data arrays so a ParaView pipeline sees the same fields in every frame."""
    root = ET.Element("VTKFile", type="UnstructuredGrid", version="0.1",
                      byte_order="LittleEndian")
    piece = ET.SubElement(ET.SubElement(root, "UnstructuredGrid"), "Piece",
                          NumberOfPoints="0", NumberOfCells="0")
    pd = ET.SubElement(piece, "PointData")
    for name, a in mesh.point_data.items():
        a = np.asarray(a)
        ncomp = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
        ET.SubElement(pd, "DataArray", type=_VTK_TYPES.get(a.dtype, "Float64"), Name=name,
                      NumberOfComponents=str(ncomp), format="ascii").text = ""
    pts = ET.SubElement(piece, "Points")
    ET.SubElement(pts, "DataArray", type="Float64", NumberOfComponents="3",
                  format="ascii").text = ""
    cells = ET.SubElement(piece, "Cells")
    for name, typ in (("connectivity", "Int64"), ("offsets", "Int64"), ("types", "UInt8")):
        ET.SubElement(cells, "DataArray", type=typ, Name=name, format="ascii").text = ""
    ET.indent(root)
    with open(path, "wb") as fh:
        fh.write(b'<?xml version="1.0"?>\n')
        ET.ElementTree(root).write(fh, encoding="utf-8", xml_declaration=False)


def _atomic_write_mesh(path: str, mesh: meshio.Mesh) -> None:
    tmp = path + ".tmp"
    if mesh.points.shape[0] == 0:
        _write_empty_vtu(tmp, mesh)
    else:
        meshio.write(tmp, mesh, file_format="vtu")
    os.replace(tmp, path)


def write_pvd(path: str, entries: list[tuple[float, str]]) -> None:
    """Write a ParaView collection of (time [s], file name) entries, atomically."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=name)
    ET.indent(root)
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(b'<?xml version="1.0"?>\n')
        ET.ElementTree(root).write(fh, encoding="utf-8", xml_declaration=False)
        fh.write(b"\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_pvd(path: str) -> list[tuple[float, str]]:
    """The (time [s], file name) entries of a ParaView collection."""
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


class VtkWriter:
    """Particle frames, their .pvd collection and the walls, in ``directory``.

    ``fields``: point-data names to write (default ``DEFAULT_FIELDS``; keys of
    ``FIELD_SOURCES`` or any particle field name such as ``"torque"`` or ``"mass"``).
    ``append=True`` (restart) continues the frames of an existing ``particles.pvd`` in
    ``directory``, dropping its frames after ``sim.time`` (written after the checkpoint).
    Use as ``sim.add_hook(writer.write, every_steps=...)`` and call :meth:`close` at the end.
    """

    def __init__(self, directory, sim, fields=None, append: bool = False):
        self.directory = os.fspath(directory)
        os.makedirs(self.directory, exist_ok=True)
        self.fields = list(DEFAULT_FIELDS if fields is None else fields)
        for name in self.fields:
            src = FIELD_SOURCES.get(name, name)
            if src not in sim.state.arrays:
                raise ValueError(f"vtk output: unknown field '{name}' (known: "
                                 f"{', '.join(FIELD_SOURCES)}, or a particle field: "
                                 f"{', '.join(sim.state.arrays)})")
        self.pvd_path = os.path.join(self.directory, "particles.pvd")
        self.walls_path = os.path.join(self.directory, "walls.vtu")
        self.walls_pvd_path = os.path.join(self.directory, "walls.pvd")
        self.entries: list[tuple[float, str]] = []
        self.wall_entries: list[tuple[float, str]] = []
        self.frame = 0
        self._all_walls = list(sim.walls) + list(getattr(sim, 'meshes', []))
        self._moving_walls = any(any(w.velocity) for w in self._all_walls)
        if append and os.path.exists(self.pvd_path):
            tol = landing_tolerance(sim.time)
            self.entries = [e for e in read_pvd(self.pvd_path) if e[0] <= sim.time + tol]
            if self._moving_walls and os.path.exists(self.walls_pvd_path):
                self.wall_entries = [e for e in read_pvd(self.walls_pvd_path)
                                     if e[0] <= sim.time + tol]
            self.frame = 1 + max((self._frame_of(name) for _, name in self.entries), default=-1)
        if self._all_walls:
            _atomic_write_mesh(self.walls_path,
                               walls_mesh(self._all_walls, sim.domain.lo, sim.domain.hi))

    @staticmethod
    def _frame_of(name: str) -> int:
        stem = os.path.splitext(os.path.basename(name))[0]
        try:
            return int(stem.rsplit("_", 1)[1])
        except (IndexError, ValueError):
            return -1

    def particle_mesh(self, sim) -> meshio.Mesh:
        """The current particles as a meshio mesh of vertices with the point data."""
        st = sim.state
        n = st.n
        x = np.array(st.x[:n], dtype=np.float64, copy=True)
        sim.domain.wrap(x)
        point_data = {}
        for name in self.fields:
            a = st.arrays[FIELD_SOURCES.get(name, name)][:n]
            point_data[name] = np.ascontiguousarray(a.reshape(n, -1) if a.ndim > 2 else a)
        cells = [("vertex", np.arange(n, dtype=np.int64).reshape(n, 1))]
        return meshio.Mesh(x, cells, point_data=point_data)

    def write(self, sim) -> str:
        """Write one particle frame at ``sim.time`` and update the .pvd; returns the file path."""
        name = f"particles_{self.frame:06d}.vtu"
        path = os.path.join(self.directory, name)
        _atomic_write_mesh(path, self.particle_mesh(sim))
        self.entries.append((float(sim.time), name))
        write_pvd(self.pvd_path, self.entries)
        if self._moving_walls:
            wname = f"walls_{self.frame:06d}.vtu"
            _atomic_write_mesh(os.path.join(self.directory, wname),
                               walls_mesh(self._all_walls, sim.domain.lo, sim.domain.hi))
            self.wall_entries.append((float(sim.time), wname))
            write_pvd(self.walls_pvd_path, self.wall_entries)
        self.frame += 1
        return path

    def close(self) -> None:
        """Write the final .pvd collection(s) (they are already valid after every write)."""
        write_pvd(self.pvd_path, self.entries)
        if self._moving_walls and self.wall_entries:
            write_pvd(self.walls_pvd_path, self.wall_entries)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
