"""VTK output of the gas of a CFD-DEM run for ParaView: ``fluid_NNNNNN.vti`` frames (XML
ImageData, one cell per fluid cell) and their time collection ``fluid.pvd``, rewritten
atomically after each frame (so a run killed at any moment leaves a collection that opens).

Cell data: ``eps`` (gas fraction [-]), ``velocity`` (interstitial gas velocity [m/s]),
``pressure`` [Pa], ``drag_coefficient`` (S_p [kg/(m^3 s)]) and ``solids_velocity`` (the
mass-weighted particle velocity deposited on the cell [m/s]; 0 where there are no
particles). With ``[fluid.averaging]``, ``fluid_mean.vti`` holds the time means (eps,
velocity, pressure, solids_velocity) at the end of the run.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from ..landing import landing_tolerance
from .vtk_output import read_pvd, write_pvd

CELL_FIELDS = ("eps", "velocity", "pressure", "drag_coefficient", "solids_velocity")


def fluid_cell_data(sim) -> dict[str, np.ndarray]:
    """The cell fields of module docstring, each (nx, ny, nz) or (nx, ny, nz, 3)."""
    fluid = sim.fluid
    st = sim.state
    gas = fluid.gas
    moving = fluid.deposit_field(st.x, np.column_stack([st.mass, st.mass[:, None] * st.v]))
    mass = moving[..., 0]
    solids = np.where(mass[..., None] > 0, moving[..., 1:4] / np.where(
        mass > 0, mass, 1.0)[..., None], 0.0)
    s_p = fluid.s_p if fluid.s_p is not None else np.zeros_like(gas.p)
    return {"eps": gas.eps, "velocity": gas.u, "pressure": gas.p, "drag_coefficient": s_p,
            "solids_velocity": solids}


def _flat(a: np.ndarray) -> np.ndarray:
    """VTK's cell order (x fastest): (nx, ny, nz[, k]) -> (n[, k])."""
    if a.ndim == 3:
        return a.ravel(order="F")
    return np.stack([a[..., k].ravel(order="F") for k in range(a.shape[-1])], axis=1)


def write_vti(path: str, grid, fields: dict[str, np.ndarray]) -> None:
    """One ImageData file of the grid's cells with ``fields`` as cell data (ASCII), written
    to a temporary name and renamed."""
    nx, ny, nz = (int(c) for c in grid.cells)
    h = grid.h
    root = ET.Element("VTKFile", type="ImageData", version="1.0", byte_order="LittleEndian")
    extent = f"0 {nx} 0 {ny} 0 {nz}"
    image = ET.SubElement(root, "ImageData", WholeExtent=extent,
                          Origin=" ".join(repr(float(v)) for v in grid.lo),
                          Spacing=" ".join(repr(float(v)) for v in h))
    piece = ET.SubElement(image, "Piece", Extent=extent)
    cells = ET.SubElement(piece, "CellData")
    for name, value in fields.items():
        flat = _flat(np.asarray(value, dtype=np.float64))
        comps = 1 if flat.ndim == 1 else flat.shape[1]
        arr = ET.SubElement(cells, "DataArray", type="Float64", Name=name,
                            NumberOfComponents=str(comps), format="ascii")
        arr.text = " ".join(repr(float(v)) for v in flat.ravel())
    tmp = path + ".tmp"
    ET.ElementTree(root).write(tmp, xml_declaration=True, encoding="utf-8")
    os.replace(tmp, path)


def read_vti(path: str) -> dict[str, np.ndarray]:
    """Cell data of a file written by :func:`write_vti`: name -> (n,) or (n, k) array in
    VTK's cell order."""
    root = ET.parse(path).getroot()
    out = {}
    for arr in root.iter("DataArray"):
        values = np.array(arr.text.split(), dtype=np.float64)
        comps = int(arr.get("NumberOfComponents", "1"))
        out[arr.get("Name")] = values if comps == 1 else values.reshape(-1, comps)
    return out


class FluidVtkWriter:
    """Writes fluid frames of ``sim`` into ``directory`` (``append``: continue the frames and
    collection of an earlier run, e.g. after a restart)."""

    def __init__(self, directory, sim, append: bool = False):
        self.directory = str(directory)
        os.makedirs(self.directory, exist_ok=True)
        self.pvd_path = os.path.join(self.directory, "fluid.pvd")
        self.entries: list[tuple[float, str]] = []
        if append and os.path.exists(self.pvd_path):
            tol = landing_tolerance(sim.time)
            self.entries = [(t, f) for t, f in read_pvd(self.pvd_path) if t <= sim.time + tol]
        self.frame = len(self.entries)

    def write(self, sim) -> str:
        name = f"fluid_{self.frame:06d}.vti"
        write_vti(os.path.join(self.directory, name), sim.fluid.grid, fluid_cell_data(sim))
        self.entries.append((float(sim.time), name))
        self.frame += 1
        write_pvd(self.pvd_path, self.entries)
        return name


def write_means(directory, sim) -> "os.PathLike":
    """``fluid_mean.vti`` of the time means of ``sim.fluid`` (:meth:`FluidCoupling.means`)
    in ``directory``; returns its path."""
    from pathlib import Path
    means = sim.fluid.means()
    path = Path(directory) / "fluid_mean.vti"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_vti(str(path), sim.fluid.grid, {k: v for k, v in means.items() if k != "time"})
    return path
