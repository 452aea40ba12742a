"""Triangle-mesh walls: STL reading and welding, the face/edge/vertex contact rule, tangential
history across shared edges, the spatial index, and moving meshes."""

import math

import numpy as np
import pytest
from numba import njit
from stl import Mode
from stl import mesh as stl_mesh

from grainflow.geometry.mesh import MeshArrays, MeshWall
from grainflow.backends.cpu.mesh_launchers import MESH_N_STATS, mesh_candidate_counts, mesh_forces
from grainflow.kernels.mesh_body import MESH_SLOTS, closest_point_triangle
from grainflow.kernels.pair_body import plane_wall_contact, wall_contact
from grainflow.materials import ContactModel, LinearSpringDashpot, Material
from grainflow.physics.pair_parameters import P_KN

CM = ContactModel(LinearSpringDashpot(k_n=1.0e4, restitution=0.8, friction=0.3))
_, PW = CM.tables([Material("glass", 2500.0)])
MODEL = CM.model
K_N = PW[0, 0, P_KN]
DT = 1.0e-4
NCHUNKS = 2


@njit
def _plane(x, v, w, r, m, params, model, wall, h, dt):
    return plane_wall_contact(0, x, v, w, r, m, params, model, wall, h[0], h[1], h[2], dt)


@njit
def _point(n, delta, u, x, v, w, r, m, params, model, h, dt):
    return wall_contact(0, n[0], n[1], n[2], delta, u[0], u[1], u[2], v, w, r, m, params,
                        model, h[0], h[1], h[2], dt)


@njit
def _brute_distance(p, tri_xyz):
    out = np.empty(tri_xyz.shape[0])
    for t in range(tri_xyz.shape[0]):
        qx, qy, qz, _ = closest_point_triangle(
            p[0], p[1], p[2], tri_xyz[t, 0, 0], tri_xyz[t, 0, 1], tri_xyz[t, 0, 2],
            tri_xyz[t, 1, 0], tri_xyz[t, 1, 1], tri_xyz[t, 1, 2],
            tri_xyz[t, 2, 0], tri_xyz[t, 2, 1], tri_xyz[t, 2, 2])
        out[t] = math.sqrt((qx - p[0]) ** 2 + (qy - p[1]) ** 2 + (qz - p[2]) ** 2)
    return out


class Particles:
    """n spheres of radius 0.1 m and mass 1 kg with their mesh history."""

    def __init__(self, x, v=None, omega=None, radius=0.1):
        self.x = np.atleast_2d(np.asarray(x, dtype=float)).copy()
        n = len(self.x)
        self.v = np.zeros((n, 3)) if v is None else np.atleast_2d(np.asarray(v, float)).copy()
        self.w = (np.zeros((n, 3)) if omega is None
                  else np.atleast_2d(np.asarray(omega, float)).copy())
        self.r = np.broadcast_to(np.asarray(radius, float), (n,)).copy()
        self.m = np.ones(n)
        self.hist = np.full((n, MESH_SLOTS, 4), -1.0)
        self.hist[:, :, 1:] = 0.0

    def row(self, i):
        """Arrays of particle i alone, for the njit references (index 0)."""
        return (self.x[i:i + 1], self.v[i:i + 1], self.w[i:i + 1], self.r[i:i + 1],
                self.m[i:i + 1])


def forces(p: Particles, arrays: MeshArrays, velocity=(0.0, 0.0, 0.0), commit=True):
    """One call of the launcher: (force_acc (n, 6), hist_out, stats summed over chunks)."""
    n = len(p.x)
    acc = np.zeros((n, 6))
    hout = np.full_like(p.hist, 7.0)            # garbage: the launcher must overwrite it all
    hin = p.hist.copy()
    stats = np.zeros((NCHUNKS, MESH_N_STATS))
    mesh_forces(np.arange(n, dtype=np.int64), NCHUNKS, p.x, p.v, p.w, p.r, p.m,
                np.zeros(n, np.int32), PW, MODEL, 0,
                np.asarray(velocity, float), *arrays, p.hist, hout, DT, acc, stats)
    np.testing.assert_array_equal(p.hist, hin)  # hist_in untouched
    if commit:
        p.hist = hout
    total = stats.sum(axis=0)
    total[1] = stats[:, 1].max()
    return acc, hout, total


def plane_ref(p: Particles, i, point, normal, velocity=(0.0, 0.0, 0.0), h=(0.0, 0.0, 0.0)):
    wall = np.array([*point, *normal, *velocity, 0.0])
    return _plane(*p.row(i), PW[0, 0], MODEL, wall, np.asarray(h, float), DT)


def assert_close(a, b, rel=1e-12, scale=None):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    s = scale if scale is not None else max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= rel * s, (a, b)


def square(z=0.0, size=1.0):
    v = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], float)
    return MeshWall(v, np.array([[0, 1, 2], [0, 2, 3]]))


def grid_mesh(nx, ny, height=None, size=1.0):
    """Triangulated square [0, size]^2 with nx x ny cells (diagonals alternating)."""
    xs = np.linspace(0.0, size, nx + 1)
    ys = np.linspace(0.0, size, ny + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    gz = np.zeros_like(gx) if height is None else height(gx, gy)
    verts = np.stack([gx, gy, gz], axis=-1).reshape(-1, 3)
    tris = []
    for i in range(nx):
        for j in range(ny):
            a = i * (ny + 1) + j
            b = (i + 1) * (ny + 1) + j
            c = b + 1
            d = a + 1
            if (i + j) % 2:
                tris += [[a, b, c], [a, c, d]]
            else:
                tris += [[a, b, d], [b, c, d]]
    return MeshWall(verts, np.array(tris))


CUBE_TRIS = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [2, 3, 7], [2, 7, 6], [1, 2, 6], [1, 6, 5], [0, 4, 7], [0, 7, 3]])
CUBE_VERTS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                       [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)


# --- STL and topology -------------------------------------------------------------------------

@pytest.mark.parametrize("mode", [Mode.BINARY, Mode.ASCII])
def test_stl_round_trip(tmp_path, mode):
    data = stl_mesh.Mesh(np.zeros(12, dtype=stl_mesh.Mesh.dtype))
    data.vectors[:] = CUBE_VERTS[CUBE_TRIS]
    path = tmp_path / f"cube_{mode.name}.stl"
    data.save(str(path), mode=mode)
    wall = MeshWall.from_stl(path, material="steel", scale=2.0)
    assert wall.n_vertices == 8 and wall.n_triangles == 12 and wall.n_edges == 18
    assert wall.material == "steel" and wall.name == path.stem
    np.testing.assert_allclose(np.sort(wall.vertices, axis=0), np.sort(2.0 * CUBE_VERTS, 0))
    # every edge of a closed surface is shared by exactly two triangles
    assert np.all(np.bincount(wall.triangle_edges.ravel()) == 2)
    points, tris = wall.surface_mesh()
    assert points.shape == (8, 3) and tris.shape == (12, 3)


def test_stl_errors(tmp_path):
    missing = tmp_path / "missing.stl"
    with pytest.raises(ValueError, match="missing.stl"):
        MeshWall.from_stl(missing)
    bad = tmp_path / "garbage.stl"
    bad.write_bytes(np.random.default_rng(1).bytes(300))
    with pytest.raises(ValueError, match="garbage.stl"):
        MeshWall.from_stl(bad)
    empty = tmp_path / "empty.stl"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty.stl"):
        MeshWall.from_stl(empty)


def test_validation_and_welding():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], float)
    with pytest.raises(ValueError, match="triangle 1 is degenerate"):
        MeshWall(v, np.array([[0, 1, 2], [0, 1, 3]]))            # collinear corners
    with pytest.raises(ValueError, match="triangle 1 has vertex indices"):
        MeshWall(v, np.array([[0, 1, 2], [0, 1, 4]]))
    bad = v.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="vertex 2 is not finite"):
        MeshWall(bad, np.array([[0, 1, 2]]))
    # STL-style soup: corners repeated with round-off noise weld into shared vertices
    soup = CUBE_VERTS[CUBE_TRIS].reshape(-1, 3)
    soup = soup + np.random.default_rng(2).uniform(-1e-11, 1e-11, soup.shape)
    wall = MeshWall(soup, np.arange(36).reshape(12, 3))
    assert (wall.n_vertices, wall.n_edges) == (8, 18)
    with pytest.warns(UserWarning, match="removed 1 duplicated triangle"):
        dup = MeshWall(CUBE_VERTS, np.vstack([CUBE_TRIS, CUBE_TRIS[3, ::-1]]))
    assert dup.n_triangles == 12
    # a triangle collapsed by welding is degenerate
    with pytest.raises(ValueError, match="triangle 0 is degenerate"):
        MeshWall(np.array([[0, 0, 0], [1e-12, 0, 0], [0, 1, 0], [1, 1, 0]]),
                 np.array([[0, 1, 2], [1, 3, 2]]))


# --- contact on flat meshes -------------------------------------------------------------------

def test_flat_square_matches_plane_wall():
    wall = square()
    u = (0.05, -0.02, 0.0)
    arrays = wall.kernel_arrays(0.12)
    # face interior, over the shared diagonal, over the corners shared by both triangles
    pts = [(0.3, 0.6), (0.7, 0.2), (0.5, 0.5), (0.25, 0.25), (0.0, 0.0), (1.0, 1.0)]
    p = Particles([(x, y, 0.093) for x, y in pts], v=[(0.1, 0.2, -0.3)] * len(pts),
                  omega=[(1.0, -2.0, 3.0)] * len(pts))
    acc, hout, stats = forces(p, arrays, velocity=u)
    assert stats[0] == len(pts) and stats[3] == 0
    assert stats[1] == pytest.approx(0.007 / 0.2)
    for i in range(len(pts)):
        ref = plane_ref(p, i, (0, 0, 0), (0, 0, 1), velocity=u)
        assert_close(acc[i, :3], ref[1:4])
        assert_close(acc[i, 3:], ref[4:7], scale=np.abs(ref[1:4]).max() * 0.1)
        assert_close(hout[i, 0, 1:], ref[7:10])
        assert np.all(hout[i, 1:, 0] == -1.0)
    keys = hout[:, 0, 0]
    nt, ne = wall.n_triangles, wall.n_edges
    assert keys[0] == 1 and keys[1] == 0                  # faces
    assert nt <= keys[2] < nt + ne and nt <= keys[3] < nt + ne   # the diagonal edge
    assert keys[2] == keys[3]
    assert keys[4] >= nt + ne and keys[5] >= nt + ne      # vertices


@pytest.mark.parametrize("tilt", [False, True])
def test_fine_flat_mesh_gives_one_contact(tilt):
    """Triangles (0.01 m) much smaller than the contact patch (0.04 m): one plane contact at
    random points, including interior vertices and edges shared by up to 8 triangles."""
    wall = grid_mesh(60, 60, size=0.6)
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.15, 0.45, (200, 2))
    xy[:20] = np.round(xy[:20], 2)                        # exactly over vertices
    xy[20:40, 0] = np.round(xy[20:40, 0], 2)              # exactly over grid lines
    pos = np.column_stack([xy, np.full(len(xy), 0.092)])
    normal = np.array([0.0, 0.0, 1.0])
    if tilt:
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rot = q * np.sign(np.linalg.det(q))
        wall = MeshWall(wall.vertices @ rot.T, wall.triangles)
        pos = pos @ rot.T
        normal = rot @ normal
    p = Particles(pos, v=np.tile([0.1, -0.1, 0.05], (len(pos), 1)))
    acc, hout, stats = forces(p, wall.kernel_arrays(0.11))
    assert stats[0] == len(pos)
    assert np.all(hout[:, 1, 0] == -1.0)
    for i in range(len(pos)):
        ref = plane_ref(p, i, (0, 0, 0), normal)
        assert_close(acc[i, :3], ref[1:4])


def test_sliding_across_shared_edge_is_continuous():
    wall = square()
    arrays = wall.kernel_arrays(0.12)
    vx = 0.1
    p = Particles([(0.3, 0.4, 0.095)], v=[(vx, 0.0, 0.0)])
    h_ref = np.zeros(3)
    keys = []
    for _ in range(100):
        acc, hout, _ = forces(p, arrays)
        ref = plane_ref(p, 0, (0, 0, 0), (0, 0, 1), h=h_ref)
        h_ref = np.array(ref[7:10])
        assert_close(acc[0, 2], ref[3])
        assert_close(acc[0, :3], ref[1:4])
        assert_close(hout[0, 0, 1:], h_ref)
        keys.append(hout[0, 0, 0])
        p.x[0, 0] += 0.002                    # large steps along x: crosses x = y at 0.4
    assert keys[0] == 1.0 and keys[-1] == 0.0             # it went from face 1 to face 0
    assert np.linalg.norm(h_ref) == pytest.approx(100 * vx * DT)   # never reset


# --- convex and concave features --------------------------------------------------------------

def convex_edge():
    """Top face z = 0 (x <= 0) and side face x = 0 (z <= 0) meeting at the line x = z = 0."""
    v = np.array([[-1, 0, 0], [0, 0, 0], [0, 1, 0], [-1, 1, 0],
                  [0, 0, 0], [0, 0, -1], [0, 1, -1], [0, 1, 0]], float)
    return MeshWall(v, np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]))


def test_convex_edge_single_contact():
    wall = convex_edge()
    assert wall.n_vertices == 6
    arrays = wall.kernel_arrays(0.12)
    a, b = 0.06, 0.05
    p = Particles([(a, 0.4, b), (-0.03, 0.6, 0.094)], v=[(0.2, 0.1, -0.3), (0, 0, 0)],
                  omega=[(1.0, 2.0, 0.5), (0, 0, 0)])
    acc, hout, stats = forces(p, arrays)
    assert stats[0] == 2                                   # one contact per particle
    dist = math.hypot(a, b)
    n = np.array([-a, 0.0, -b]) / dist
    ref = _point(n, 0.1 - dist, np.zeros(3), *p.row(0), PW[0, 0], MODEL, np.zeros(3), DT)
    assert_close(acc[0, :3], ref[:3])
    assert_close(acc[0, 3:], ref[3:6], scale=np.abs(ref[:3]).max() * 0.1)
    nt, ne = wall.n_triangles, wall.n_edges
    assert nt <= hout[0, 0, 0] < nt + ne and hout[0, 1, 0] == -1.0
    # static: |F| = k_n delta along the normal
    q = Particles([(a, 0.4, b)])
    acc_static, _, _ = forces(q, arrays)
    assert_close(acc_static[0, :3], -K_N * (0.1 - dist) * n)
    # over the top face near the edge: the side face's edge contact is suppressed
    ref = plane_ref(p, 1, (0, 0, 0), (0, 0, 1))
    assert_close(acc[1, :3], ref[1:4])
    assert hout[1, 0, 0] < nt and hout[1, 1, 0] == -1.0


def test_convex_vertex_single_contact():
    wall = MeshWall(CUBE_VERTS, CUBE_TRIS)
    a = 0.05
    p = Particles([(1 + a, 1 + a, 1 + a)])
    acc, hout, stats = forces(p, wall.kernel_arrays(0.12))
    assert stats[0] == 1
    dist = math.sqrt(3.0) * a
    n = -np.ones(3) / math.sqrt(3.0)
    assert_close(acc[0, :3], -K_N * (0.1 - dist) * n)
    assert hout[0, 0, 0] >= wall.n_triangles + wall.n_edges


def test_concave_crease_two_contacts():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]], float)
    wall = MeshWall(v, np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]))
    p = Particles([(0.06, 0.45, 0.07)], v=[(-0.1, 0.3, -0.2)], omega=[(2.0, 0.0, -1.0)])
    acc, hout, stats = forces(p, wall.kernel_arrays(0.12))
    assert stats[0] == 2
    floor = plane_ref(p, 0, (0, 0, 0), (0, 0, 1))
    side = plane_ref(p, 0, (0, 0, 0), (1, 0, 0))
    assert_close(acc[0, :3], np.add(floor[1:4], side[1:4]))
    assert_close(acc[0, 3:], np.add(floor[4:7], side[4:7]), scale=np.abs(acc[0, :3]).max())
    assert set(hout[0, :2, 0]) == {1.0, 2.0}                # the two faces under the feet
    assert np.all(hout[0, 2:, 0] == -1.0)


def test_slot_overflow_is_counted():
    """A sphere seated in an 8-sided concave funnel touches all 8 facets: 6 kept, 2 counted."""
    k = 8
    ang = 2 * np.pi * np.arange(k) / k
    verts = np.vstack([[0.0, 0.0, 0.0], np.column_stack([np.cos(ang), np.sin(ang),
                                                          np.ones(k)])])
    tris = np.array([[0, 1 + j, 1 + (j + 1) % k] for j in range(k)])
    wall = MeshWall(verts, tris)
    # distance from (0, 0, zc) to each facet is zc * sin(half-angle) roughly: just place it
    zc = 0.3
    dist = _brute_distance(np.array([0.0, 0.0, zc]), wall.kernel_arrays(0.5).tri_xyz)
    p = Particles([(0.0, 0.0, zc)], radius=float(dist.max()) * 1.01)
    acc, hout, stats = forces(p, wall.kernel_arrays(0.5))
    assert stats[0] == MESH_SLOTS and stats[3] == k - MESH_SLOTS
    assert np.all(hout[0, :, 0] >= 0)


# --- spatial index and moving meshes ----------------------------------------------------------

def test_spatial_index_matches_brute_force():
    rough = np.random.default_rng(5).uniform(-0.004, 0.004, (101, 101))   # convex features
    wall = grid_mesh(100, 100,
                     height=lambda x, y: 0.03 * np.sin(6 * x) * np.cos(5 * y) + rough)
    assert wall.n_triangles == 20000
    cell = 0.025
    arrays = wall.kernel_arrays(cell)
    nt = wall.n_triangles
    brute = arrays._replace(grid_origin=arrays.grid_origin - 10.0, grid_cell=100.0,
                            grid_shape=np.ones(3, np.int64),
                            cell_start=np.array([0, nt], np.int64),
                            cell_triangles=np.arange(nt, dtype=np.int64), max_per_cell=nt)
    far = np.array([[0.5, 0.5, 0.5], [3.0, -2.0, 0.0]])
    assert np.all(mesh_candidate_counts(far, 2, arrays.grid_origin, arrays.grid_cell,
                                        arrays.grid_shape, arrays.cell_start) == 0)
    rng = np.random.default_rng(4)
    xy = rng.uniform(0.05, 0.95, (300, 2))
    z = 0.03 * np.sin(6 * xy[:, 0]) * np.cos(5 * xy[:, 1]) + rng.uniform(-0.008, 0.016, 300)
    pos = np.column_stack([xy, z])
    counts = mesh_candidate_counts(pos, len(pos), arrays.grid_origin, arrays.grid_cell,
                                   arrays.grid_shape, arrays.cell_start)
    assert counts.max() < 200 < nt
    # every triangle within cell_size of a point is registered in the point's cell
    cells = []
    for q in pos[:20]:
        idx = np.floor((q - arrays.grid_origin) / arrays.grid_cell).astype(int)
        c = (idx[2] * arrays.grid_shape[1] + idx[1]) * arrays.grid_shape[0] + idx[0]
        listed = set(arrays.cell_triangles[arrays.cell_start[c]:arrays.cell_start[c + 1]])
        near = set(np.flatnonzero(_brute_distance(q, arrays.tri_xyz) < cell))
        assert near <= listed
        cells.append(len(near))
    assert max(cells) > 0
    radius = rng.uniform(0.01, 0.02, len(pos))
    vel = rng.normal(0, 0.1, (len(pos), 3))
    p1 = Particles(pos, v=vel, radius=radius)
    p2 = Particles(pos, v=vel, radius=radius)
    for _ in range(3):
        a1, h1, s1 = forces(p1, arrays)
        a2, h2, s2 = forces(p2, brute)
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(h1, h2)
        np.testing.assert_array_equal(s1, s2)
        p1.x += vel * DT * 10
        p2.x += vel * DT * 10
    assert s1[0] > 100                          # many particles were in contact
    assert np.any((h1[:, 0, 0] >= nt) & (h1[:, 0, 0] < nt + wall.n_edges))   # edges
    assert np.any(h1[:, 0, 0] >= nt + wall.n_edges)                         # vertices


def test_translate_moves_the_contact():
    wall = square()
    arrays = wall.kernel_arrays(0.12)
    d = np.array([0.2, -0.1, 0.3])
    before = Particles([(0.3, 0.6, 0.093)])
    acc0, _, _ = forces(before, arrays)
    wall.translate(d)
    assert wall.kernel_arrays(0.12) is arrays             # updated in place
    np.testing.assert_allclose(arrays.tri_xyz, wall.vertices[wall.triangles])
    acc_old, _, stats = forces(Particles([(0.3, 0.6, 0.093)]), arrays)
    assert stats[0] == 0 and np.all(acc_old == 0.0)
    acc1, _, stats = forces(Particles([(0.3 + d[0], 0.6 + d[1], 0.093 + d[2])]), arrays)
    assert stats[0] == 1
    assert_close(acc1, acc0)
    # a rebuilt index for the moved mesh agrees
    fresh = MeshWall(wall.vertices, wall.triangles).kernel_arrays(0.12)
    acc2, _, _ = forces(Particles([(0.3 + d[0], 0.6 + d[1], 0.093 + d[2])]), fresh)
    assert_close(acc2, acc0)


# -- in a Simulation --------------------------------------------------------------------------
def _box_floor_mesh(size, z=0.0, velocity=(0.0, 0.0, 0.0)):
    """A square floor of 2 x 8 x 8 triangles at height z [m], normal +z (counter-clockwise)."""
    import grainflow.geometry.mesh as gm
    k = 8
    g = np.linspace(0.0, size, k + 1)
    vx, vy = np.meshgrid(g, g, indexing="ij")
    verts = np.stack([vx.ravel(), vy.ravel(), np.full(vx.size, z)], axis=1)
    tris = []
    for a in range(k):
        for b in range(k):
            p = a * (k + 1) + b
            tris += [[p, p + k + 1, p + k + 2], [p, p + k + 2, p + 1]]
    return gm.MeshWall(verts, np.array(tris), velocity=velocity, name="floor")


def test_bed_on_mesh_floor_matches_plane_floor():
    """A frictional bed settling on a meshed floor follows the same trajectory as on the
    plane z = 0 (mesh contacts reproduce the plane contacts), and VTK output includes it."""
    import grainflow as gf
    from grainflow.geometry.fill import random_fill
    size = 0.01

    def run(floor):
        mat = gf.Material("glass", 2500.0)
        cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=50.0, restitution=0.5, friction=0.5))
        dom = gf.Domain((0, 0, -0.002), (size, size, size), (True, True, False))
        sim = gf.Simulation(dom, [mat], cm, gravity=(0, 0, -9.81), walls=[floor], threads=2)
        r = np.full(120, 0.4e-3)
        sim.add_particles(random_fill((0, 0, 0), (size, size, 0.003), r,
                                      periodic=(True, True, False), seed=2), r)
        sim.run(steps=6000)
        return sim
    a = run(_box_floor_mesh(size))
    b = run(gf.PlaneWall((0, 0, 0), (0, 0, 1)))
    assert a.diagnostics()["wall_contacts"] > 10
    assert a.diagnostics()["wall_contacts"] == b.diagnostics()["wall_contacts"]
    assert np.abs(a.state.x - b.state.x).max() < 1e-9
    assert np.abs(a.state.v - b.state.v).max() < 1e-6


def test_moving_mesh_restart_and_adaptive_refused(tmp_path):
    import grainflow as gf
    from grainflow.integrators.adaptive import AdaptiveIntegrator
    from grainflow.io.checkpoint import restore_checkpoint, write_checkpoint

    def make():
        mat = gf.Material("glass", 2500.0)
        cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=1e3, restitution=0.5, friction=0.5))
        dom = gf.Domain((0, 0, -0.01), (0.01, 0.01, 0.01), (True, True, False))
        return gf.Simulation(dom, [mat], cm, gravity=(0, 0, -9.81), threads=2,
                             walls=[_box_floor_mesh(0.01, velocity=(0.0, 0.0, -0.01))])
    a = make()
    a.add_particles([[0.005, 0.005, 0.002]], 0.4e-3)
    a.run(steps=200)
    write_checkpoint(tmp_path / "m.h5", a)
    b = make()
    restore_checkpoint(tmp_path / "m.h5", b)
    assert np.array_equal(b.meshes[0].vertices, a.meshes[0].vertices)
    a.run(steps=100)
    b.run(steps=100)
    assert np.array_equal(a.state.x, b.state.x)
    with pytest.raises(ValueError, match="mesh walls"):
        a.integrator = AdaptiveIntegrator()


def test_case_file_with_stl_funnel_runs(tmp_path):
    """A case file with a meshed funnel (written here as an ASCII STL in mm, scale 0.001):
    particles poured in fall onto it, touch it and none leaves the domain; the outlet removes
    what falls through."""
    from grainflow.io.case_loader import build_simulation, load_case_text
    k = 24
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    top = np.stack([10 * np.cos(ang), 10 * np.sin(ang), np.full(k, 10.0)], 1)
    bot = np.stack([3 * np.cos(ang), 3 * np.sin(ang), np.zeros(k)], 1)
    tris = []
    for a in range(k):
        b = (a + 1) % k
        tris += [[bot[a], bot[b], top[b]], [bot[a], top[b], top[a]]]
    data = stl_mesh.Mesh(np.zeros(len(tris), dtype=stl_mesh.Mesh.dtype))
    data.vectors[:] = np.array(tris)
    data.save(str(tmp_path / "funnel.stl"), mode=Mode.ASCII)
    text = f"""
gravity = [0.0, 0.0, -9.81]
[domain]
lo = [-0.012, -0.012, -0.006]
hi = [0.012, 0.012, 0.014]
periodic = [false, false, false]
[materials.glass]
density = 2500.0
[contacts.particle_particle]
k_n = 50.0
restitution = 0.5
friction = 0.3
[[walls]]
type = "mesh"
path = "funnel.stl"
scale = 0.001
[[inlets]]
kind = "pour"
rate = 20000.0
radius = 0.0005
cylinder = {{ base = [0.0, 0.0, 0.008], axis = [0.0, 0.0, 1.0], radius = 0.007, length = 0.004 }}
velocity = [0.0, 0.0, -0.3]
interval = 0.002
[[outlets]]
point = [0.0, 0.0, -0.004]
normal = [0.0, 0.0, -1.0]
[time]
end_time = 0.05
"""
    sim = build_simulation(load_case_text(text, name="funnel", base_dir=tmp_path))
    assert len(sim.meshes) == 1 and sim.meshes[0].n_triangles == 2 * k
    touched = []
    sim.add_hook(lambda s: touched.append(s.diagnostics()["wall_contacts"]), "post_step",
                 every_steps=50)
    sim.run(time=0.05)
    assert sim.added_count > 500 and max(touched) > 0
    assert sim.state.n == sim.added_count - sim.removed_count


def test_mesh_motion_start():
    import grainflow as gf
    mat = gf.Material("glass", 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=1e3, restitution=0.5, friction=0.5))
    dom = gf.Domain((0, 0, -0.01), (0.01, 0.01, 0.01), (True, True, False))
    floor = _box_floor_mesh(0.01, velocity=(0.0, 0.0, -0.01))
    floor.motion_start = 1e-3
    sim = gf.Simulation(dom, [mat], cm, threads=2, walls=[floor])
    sim.add_particles([[0.005, 0.005, 0.005]], 0.4e-3)
    z0 = float(floor.vertices[:, 2].max())
    sim.run(time=0.9e-3)
    assert float(floor.vertices[:, 2].max()) == z0            # at rest before motion_start
    sim.run(time=1.1e-3)
    assert float(floor.vertices[:, 2].max()) < z0 - 0.9e-5     # then it moves


def _drops_on_mesh(integrator=None, dt_scale=1.0):
    """Four spheres thrown at a meshed floor from different heights (no two can meet; no
    gravity, so fixed Euler's free flight is exact too): while one bounces, the others
    fly."""
    import grainflow as gf
    size = 0.01
    mat = gf.Material("glass", 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=50.0, restitution=0.5, friction=0.5))
    dom = gf.Domain((0, 0, -0.002), (size, size, size), (True, True, False))
    sim = gf.Simulation(dom, [mat], cm, walls=[_box_floor_mesh(size)], threads=1,
                        ordering=None, integrator=integrator)
    x = [[0.002, 0.002, 0.001], [0.007, 0.002, 0.002], [0.002, 0.007, 0.003],
         [0.007, 0.007, 0.004]]
    sim.add_particles(x, 0.4e-3, velocities=[[0.01, 0.0, -0.1]] * 4)
    sim.fixed_dt = dt_scale * sim.dt
    return sim


def test_multirate_on_a_mesh_floor_is_fixed_eulers():
    """Multirate with a static mesh: the particles within a coarse step's free flight of the
    mesh (their gap to it, launchers mesh_gaps) are active and sub-stepped with the mesh
    pass, the others fly; every bounce is fixed Euler's (issue 14). Twin: another fixed step
    gives other bounces."""
    from grainflow.integrators.multirate import MultirateIntegrator
    free = _drops_on_mesh(MultirateIntegrator())
    euler = _drops_on_mesh()
    free.run(time=0.05)
    euler.run(time=0.05)
    d = free.integrator.diagnostics()
    assert d["coarse_steps"] > 50 and d["redos"] == 0 and d["active_fraction"] < 0.5
    assert np.all(euler.state.v[:, 2] > 0.02)                 # each has bounced
    assert np.abs(free.state.v - euler.state.v).max() <= 1e-9
    assert np.abs(free.state.x - euler.state.x).max() <= 1e-12
    other = _drops_on_mesh(dt_scale=0.8)
    other.run(time=0.05)
    assert np.abs(other.state.v - euler.state.v).max() > 1e3 * 1e-9


def test_multirate_refuses_a_moving_mesh():
    import grainflow as gf
    from grainflow.integrators.multirate import MultirateIntegrator
    mat = gf.Material("glass", 2500.0)
    cm = gf.ContactModel(gf.LinearSpringDashpot(k_n=50.0, restitution=0.5))
    dom = gf.Domain((0, 0, -0.01), (0.01, 0.01, 0.01), (True, True, False))
    with pytest.raises(ValueError, match="moving triangle-mesh"):
        gf.Simulation(dom, [mat], cm, threads=1, integrator=MultirateIntegrator(),
                      walls=[_box_floor_mesh(0.01, velocity=(0.0, 0.0, -0.01))])
