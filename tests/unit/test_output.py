"""VTK output (grainflow.io.vtk_output) and monitors (grainflow.io.monitors)."""

import csv
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill
from grainflow.io.monitors import LEADING_COLUMNS, MonitorWriter, plot_monitors, read_monitors
from grainflow.io.vtk_output import VtkWriter, plane_box_polygon, read_pvd

L = 0.01  # [m]


def build(n=40, walls_axes=(2,), periodic=(True, True, False)):
    mat = gf.Material("glass", 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=1e4, restitution=0.9, friction=0.3))
    dom = gf.Domain((0, 0, 0), (L, L, L), periodic)
    walls = gf.box_walls((0, 0, 0), (L, L, L), axes=walls_axes)
    sim = gf.Simulation(dom, [mat], cm, gravity=(0, 0, -9.81), walls=walls, threads=2)
    r = np.random.default_rng(0).uniform(0.4e-3, 0.6e-3, n)
    x = random_fill((0, 0, 0), (L, L, L), r, periodic=periodic, seed=1)
    sim.add_particles(x, r, velocities=gaussian_velocities(n, 1.0, seed=2),
                      omega=np.random.default_rng(3).normal(size=(n, 3)))
    return sim


def _check_frame(path, sim):
    m = meshio.read(path)
    x = sim.state.x.copy()
    sim.domain.wrap(x)
    assert np.array_equal(m.points, x)
    assert m.cells[0].type == "vertex" and m.cells[0].data.shape == (sim.state.n, 1)
    pd = m.point_data
    assert np.array_equal(pd["velocity"], sim.state.v)
    assert np.array_equal(pd["omega"], sim.state.omega)
    assert np.array_equal(pd["force"], sim.state.force)
    assert np.array_equal(pd["radius"], sim.state.radius)
    assert np.array_equal(pd["id"], sim.state.id)
    assert np.array_equal(pd["type"], sim.state.type)


def test_vtk_frames_and_pvd(tmp_path):
    sim = build()
    w = VtkWriter(tmp_path / "vtk", sim)
    sim.run(steps=30)
    w.write(sim)
    _check_frame(tmp_path / "vtk" / "particles_000000.vtu", sim)
    t0 = sim.time
    # the collection is valid after every write (a killed run still opens)
    assert read_pvd(str(tmp_path / "vtk" / "particles.pvd")) == [(t0, "particles_000000.vtu")]
    sim.run(steps=30)
    w.write(sim)
    _check_frame(tmp_path / "vtk" / "particles_000001.vtu", sim)
    w.close()
    root = ET.parse(tmp_path / "vtk" / "particles.pvd").getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    sets = root.findall("./Collection/DataSet")
    assert [d.get("file") for d in sets] == ["particles_000000.vtu", "particles_000001.vtu"]
    assert [float(d.get("timestep")) for d in sets] == [t0, sim.time]
    assert not list((tmp_path / "vtk").glob("*.tmp"))


def test_vtk_fields_and_unknown_field(tmp_path):
    sim = build()
    sim.run(steps=2)
    w = VtkWriter(tmp_path, sim, fields=["velocity", "torque", "mass"])
    m = meshio.read(w.write(sim))
    assert set(m.point_data) == {"velocity", "torque", "mass"}
    assert np.array_equal(m.point_data["torque"], sim.state.torque)
    with pytest.raises(ValueError, match="unknown field 'speed'"):
        VtkWriter(tmp_path, sim, fields=["speed"])


def test_vtk_append_on_restart(tmp_path):
    sim = build()
    w = VtkWriter(tmp_path, sim)
    times = []
    for _ in range(3):
        sim.run(steps=5)
        w.write(sim)
        times.append(sim.time)
    w.close()
    sim.time = times[0]           # as if restored from a checkpoint taken after frame 0
    w2 = VtkWriter(tmp_path, sim, append=True)
    sim.run(steps=7)
    w2.write(sim)
    assert read_pvd(str(tmp_path / "particles.pvd")) == [
        (times[0], "particles_000000.vtu"), (sim.time, "particles_000001.vtu")]


def test_walls_file(tmp_path):
    sim = build(walls_axes=(0, 2), periodic=(False, True, False))
    sim.walls.append(gf.PlaneWall((0.0, 0.0, 0.3 * L), (0.0, 1.0, 1.0)))  # oblique: a cut
    VtkWriter(tmp_path, sim)
    m = meshio.read(tmp_path / "walls.vtu")
    tri = m.cells_dict["triangle"]
    wall = m.cell_data_dict["wall"]["triangle"]
    assert sorted(set(wall.tolist())) == list(range(len(sim.walls)))
    for k, w in enumerate(sim.walls):
        pts = m.points[tri[wall == k].ravel()]
        dist = (pts - np.asarray(w.point)) @ np.asarray(w.normal)
        assert np.abs(dist).max() < 1e-15
        assert np.all(pts >= -1e-15) and np.all(pts <= L + 1e-15)   # clipped to the box
    # the face planes are drawn as the full face: area L^2 each
    for k in range(4):
        area = 0.0
        for t in tri[wall == k]:
            a, b, c = m.points[t]
            area += 0.5 * np.linalg.norm(np.cross(b - a, c - a))
        assert area == pytest.approx(L * L, rel=1e-12)


def test_plane_box_polygon_hexagon():
    """The plane x+y+z = 1.5 cuts the unit cube in a regular hexagon; a far plane misses."""
    poly = plane_box_polygon((0.5, 0.5, 0.5), (1, 1, 1), (0, 0, 0), (1, 1, 1))
    assert poly.shape == (6, 3)
    assert np.allclose(poly.sum(axis=1), 1.5)
    side = np.linalg.norm(poly - np.roll(poly, 1, axis=0), axis=1)
    assert np.allclose(side, np.sqrt(0.5))          # in order around it: all sides equal
    assert plane_box_polygon((0, 0, 5), (0, 0, 1), (0, 0, 0), (1, 1, 1)).shape == (0, 3)


def test_monitors_rows_equal_diagnostics(tmp_path):
    sim = build()
    path = tmp_path / "mon" / "monitors.csv"
    mw = MonitorWriter(path)
    seen = []
    sim.add_hook(mw.write, every_steps=10)
    sim.add_hook(lambda s: seen.append(s.diagnostics()), every_steps=10)
    sim.run(steps=50)
    with open(path, newline="") as fh:          # flushed row by row, before close
        rows = list(csv.reader(fh))
    assert len(rows) == 1 + 5
    mw.close()
    header = rows[0]
    assert tuple(header[: len(LEADING_COLUMNS)]) == LEADING_COLUMNS
    assert set(header) == set(seen[0])
    cols = read_monitors(path)
    for k, d in enumerate(seen):
        for name, value in d.items():
            assert cols[name][k] == value, name
    assert cols["time"][-1] == sim.time and cols["dt"][-1] == sim._last_dt

    # restart: append, no second header, rows after the restart time dropped
    sim2 = build()
    sim2.time = seen[2]["time"]
    sim2.step_count = seen[2]["step"]
    mw2 = MonitorWriter(path, append=True)
    sim2.run(steps=10)            # from t2: the next row lands on row 3's time
    sim2.time = seen[3]["time"]
    mw2.write(sim2)
    mw2.close()
    with open(path, newline="") as fh:
        rows2 = list(csv.reader(fh))
    assert rows2[0] == header and header not in rows2[1:]
    assert len(rows2) == 1 + 4 and rows2[1:4] == rows[1:4]


def test_plot_monitors_png(tmp_path):
    sim = build()
    path = tmp_path / "monitors.csv"
    with MonitorWriter(path) as mw:
        for _ in range(6):
            sim.run(steps=5)
            mw.write(sim)
    png = tmp_path / "plots" / "monitors.png"
    plot_monitors(path, png)
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    import matplotlib.image as mpimg
    img = mpimg.imread(png)
    assert img.shape[0] > 500 and img.shape[1] > 500


def test_vtk_empty_frame(tmp_path):
    """A frame with no particles (a filling hopper) is still a valid grid with the same arrays."""
    mat = gf.Material("glass", 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=1e4, restitution=0.9))
    sim = gf.Simulation(gf.Domain((0, 0, 0), (L, L, L)), [mat], cm,
                        walls=gf.box_walls((0, 0, 0), (L, L, L)), threads=2)
    w = VtkWriter(tmp_path, sim)
    path = w.write(sim)
    piece = ET.parse(path).getroot().find("./UnstructuredGrid/Piece")
    assert piece.get("NumberOfPoints") == "0"
    assert [d.get("Name") for d in piece.findall("./PointData/DataArray")] == \
        ["velocity", "omega", "radius", "id", "type", "force"]
    assert read_pvd(str(tmp_path / "particles.pvd")) == [(0.0, "particles_000000.vtu")]
    assert meshio.read(tmp_path / "walls.vtu").cells_dict["triangle"].shape == (12, 3)
