"""Cylinder, cone and disk walls against the analytic plane-equivalent contact.

For a sphere touching a smooth surface the contact is the plane contact with the tangent plane
at the closest surface point (same overlap, normal and relative velocity), so the kernel of a
surface of revolution must reproduce :func:`plane_wall_contact` on that plane to round-off,
friction history included. Rims (orifice edges) are sphere-point contacts: the plane through
the rim point normal to the centre-to-rim direction.
"""

import math

import numpy as np
import pytest
from numba import njit

from grainflow import ContactModel, Domain, LinearSpringDashpot, Material, PlaneWall, Simulation
from grainflow.geometry.walls import RevolvedWall, mark_joined_rims
from grainflow.kernels.pair_body import (any_wall_contact, plane_wall_contact,
                                       revolved_out_of_reach)

RADIUS = 1.0e-3          # [m]
DENSITY = 2500.0         # [kg/m^3]


@njit
def _call(kernel_id, x, v, omega, radius, mass, params, model, wall, h):
    # particle index 0 as the launchers pass it (uint64): the wall dispatch, compiled as its
    # own function, is then the one the runs compiled, not a second specialisation
    if kernel_id == 0:
        return any_wall_contact(np.uint64(0), x, v, omega, radius, mass, params, model, wall,
                                h[0], h[1], h[2], 1e-6)
    return plane_wall_contact(0, x, v, omega, radius, mass, params, model, wall,
                              h[0], h[1], h[2], 1e-6)


def _model():
    mat = Material("glass", DENSITY)
    law = LinearSpringDashpot(k_n=1.0e4, restitution=0.7, friction=0.4)
    cm = ContactModel(law, law)
    pp, pw = cm.tables([mat])
    return cm, pw[0, cm.wall_material_index("wall")]


def _contact(wall_row, centre, vel, spin, hist):
    cm, params = _model()
    x = np.array([centre], float)
    mass = np.array([DENSITY * 4 / 3 * math.pi * RADIUS ** 3])
    return _call(0, x, np.array([vel], float), np.array([spin], float), np.array([RADIUS]),
                 mass, params, cm.model, wall_row, np.asarray(hist, float))


def _plane(point, normal, centre, vel, spin, hist, wall_velocity=(0.0, 0.0, 0.0)):
    cm, params = _model()
    row = PlaneWall(point, normal, velocity=wall_velocity).row(0)
    x = np.array([centre], float)
    mass = np.array([DENSITY * 4 / 3 * math.pi * RADIUS ** 3])
    return _call(1, x, np.array([vel], float), np.array([spin], float), np.array([RADIUS]),
                 mass, params, cm.model, row, np.asarray(hist, float))


def _close(a, b, rel=1e-12):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= rel * scale, (a, b)


VEL = (0.03, -0.2, 0.11)
SPIN = (5.0, -3.0, 8.0)
HIST = (2e-6, -1e-6, 3e-6)


def _axis(theta, phi):
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                     math.cos(theta)])


def _frame(u):
    e1 = np.cross(u, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(u, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


@pytest.mark.parametrize("theta,phi,az", [(0.0, 0.0, 0.3), (1.1, 0.4, 2.0), (2.5, -1.3, 4.4)])
def test_cylinder_inner_contact_equals_tangent_plane(theta, phi, az):
    u = _axis(theta, phi)
    base = np.array([0.01, -0.02, 0.005])
    R, L = 8e-3, 0.03
    wall = RevolvedWall.cylinder(tuple(base), tuple(u), R, L)
    e1, e2 = _frame(u)
    er = math.cos(az) * e1 + math.sin(az) * e2
    t, overlap = 0.4 * L, 0.03 * RADIUS
    centre = base + t * u + (R - RADIUS + overlap) * er
    got = _contact(wall.row(0), centre, VEL, SPIN, HIST)
    want = _plane(tuple(base + t * u + R * er), tuple(-er), centre, VEL, SPIN, HIST)
    assert got[0] == pytest.approx(overlap, rel=1e-9)
    _close(got, want)


@pytest.mark.parametrize("r_base,r_top", [(2e-3, 9e-3), (9e-3, 0.0)])
def test_cone_inner_contact_equals_tangent_plane(r_base, r_top):
    u = _axis(0.7, 2.1)
    base = np.array([0.0, 0.01, 0.02])
    L = 0.012
    wall = RevolvedWall.cone(tuple(base), tuple(u), r_base, r_top, L)
    e1, e2 = _frame(u)
    er = math.cos(1.0) * e1 + math.sin(1.0) * e2
    # inner unit normal in (t, rho): (dr, -dt) / |.|
    dt_, dr = L, r_top - r_base
    n_t, n_r = dr / math.hypot(dt_, dr), -dt_ / math.hypot(dt_, dr)
    s, overlap = 0.55, 0.02 * RADIUS
    foot_t, foot_r = s * L, r_base + s * dr
    foot = base + foot_t * u + foot_r * er
    inner = n_t * u + n_r * er
    centre = foot + (RADIUS - overlap) * inner
    got = _contact(wall.row(0), centre, VEL, SPIN, HIST)
    want = _plane(tuple(foot), tuple(inner), centre, VEL, SPIN, HIST)
    assert got[0] == pytest.approx(overlap, rel=1e-9)
    _close(got, want)


def test_disk_face_and_orifice_rim():
    u = np.array([0.0, 0.0, 1.0])
    wall = RevolvedWall.disk((0.0, 0.0, 0.0), tuple(u), 0.02, 3e-3)
    # face: above the annulus
    centre = np.array([6e-3, 1e-3, RADIUS - 1e-5])
    _close(_contact(wall.row(0), centre, VEL, SPIN, HIST),
           _plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), centre, VEL, SPIN, HIST))
    # rim: the sphere passes the orifice edge; contact with the rim point
    er = np.array([math.cos(0.5), math.sin(0.5), 0.0])
    rim = 3e-3 * er
    direction = -0.6 * er + 0.8 * u          # from the rim point to the centre
    centre = rim + (RADIUS - 2e-5) * direction
    got = _contact(wall.row(0), centre, VEL, SPIN, HIST)
    want = _plane(tuple(rim), tuple(direction), centre, VEL, SPIN, HIST)
    assert got[0] == pytest.approx(2e-5, rel=1e-9)
    _close(got, want)
    # well inside the orifice, far from the rim: no contact
    assert _contact(wall.row(0), np.array([0.0, 0.0, 0.0]), VEL, SPIN, HIST)[0] == 0.0


def test_thin_shell_is_solid_from_both_sides():
    """A particle under an orifice plate (it has left through the hole) is pushed down, away
    from the plate, by the same contact as from above."""
    plate = RevolvedWall.disk((0, 0, 0), (0, 0, 1), 0.02, 3e-3)
    above = _contact(plate.row(0), np.array([6e-3, 0.0, 0.8 * RADIUS]), (0, 0, 0), (0, 0, 0),
                     (0, 0, 0))
    below = _contact(plate.row(0), np.array([6e-3, 0.0, -0.8 * RADIUS]), (0, 0, 0), (0, 0, 0),
                     (0, 0, 0))
    assert above[0] == pytest.approx(0.2 * RADIUS, rel=1e-12) and above[3] > 0.0
    assert below[0] == pytest.approx(0.2 * RADIUS, rel=1e-12)
    assert below[3] == pytest.approx(-above[3], rel=1e-12)


def test_numpy_overlap_twin_matches_kernel():
    rng = np.random.default_rng(3)
    walls = [RevolvedWall.cylinder((0, 0, 0), (0, 0, 1), 4e-3, 0.01),
             RevolvedWall.cone((0, 0, 0), (0, 1, 1), 1.5e-3, 6e-3, 0.01),
             RevolvedWall.disk((0, 0, 0.01), (0, 0, 1), 6e-3, 2e-3)]
    for w in walls:
        x = rng.uniform(-7e-3, 1.2e-2, size=(400, 3))
        ov = w.overlap(x, np.full(400, RADIUS))
        for k in range(400):
            got = _contact(w.row(0), x[k], (0, 0, 0), (0, 0, 0), (0, 0, 0))[0]
            assert got == pytest.approx(max(ov[k], 0.0), abs=1e-15)


def test_joined_rims_are_not_edges():
    z = (0.0, 0.0, 1.0)
    cone = RevolvedWall.cone((0, 0, 0), z, 2e-3, 8e-3, 6e-3)          # funnel, orifice at z=0
    cyl = RevolvedWall.cylinder((0, 0, 6e-3), z, 8e-3, 0.02)           # bin above it
    spout = RevolvedWall.cylinder((0, 0, -4e-3), z, 2e-3, 4e-3)       # pipe below: convex joint
    mark_joined_rims([cone, cyl, spout])
    assert cone.rim_edges == (True, False)
    assert cyl.rim_edges == (False, True)
    assert spout.rim_edges == (True, True)
    plate = RevolvedWall.disk((0, 0, 0), z, 8e-3, 2e-3)               # flat silo bottom
    bin_ = RevolvedWall.cylinder((0, 0, 0), z, 8e-3, 0.02)
    mark_joined_rims([plate, bin_])
    assert plate.rim_edges == (True, False) and bin_.rim_edges == (False, True)
    # the corner particle of the flat silo feels exactly the two faces
    centre = np.array([8e-3 - RADIUS + 1e-5, 0.0, RADIUS - 1e-5])
    got = [_contact(w.row(0), centre, (0, 0, 0), (0, 0, 0), (0, 0, 0)) for w in (plate, bin_)]
    assert got[0][0] == pytest.approx(1e-5, rel=1e-9)
    assert got[1][0] == pytest.approx(1e-5, rel=1e-9)


def test_wall_velocity_enters_relative_velocity():
    wall = RevolvedWall.cylinder((0, 0, 0), (0, 0, 1), 5e-3, 0.02, velocity=(0.0, 0.0, 0.3))
    centre = np.array([5e-3 - RADIUS + 1e-6, 0.0, 0.01])
    # particle moving with the wall, no spin: only the normal spring, no damping, no friction
    got = _contact(wall.row(0), centre, (0.0, 0.0, 0.3), (0, 0, 0), (0, 0, 0))
    k_n = 1.0e4
    assert got[1] == pytest.approx(-k_n * 1e-6, rel=1e-9)     # towards the axis
    assert abs(got[3]) < 1e-15 and abs(got[2]) < 1e-15


def _sim(walls, gravity):
    mat = Material("glass", DENSITY)
    law = LinearSpringDashpot(k_n=1.0e4, restitution=0.3, friction=0.0)
    return Simulation(Domain((-0.03,) * 3, (0.03,) * 3), [mat], ContactModel(law, law),
                      gravity=gravity, walls=walls)


def test_sphere_rests_on_tilted_cylinder_at_analytic_depth():
    """Gravity along -z, cylinder axis horizontal-ish (in the x-y plane): the sphere settles at
    the bottom line with overlap m g / k_n (LSD)."""
    u = (math.cos(0.3), math.sin(0.3), 0.0)
    R = 6e-3
    sim = _sim([RevolvedWall.cylinder((0, 0, 0), u, R, 0.02)], (0.0, 0.0, -9.81))
    sim.add_particles([[0.01 * u[0], 0.01 * u[1], -R + RADIUS + 2e-4]], RADIUS)
    sim.run(time=0.15)
    m = sim.state.mass[0]
    depth = m * 9.81 / 1.0e4
    assert abs(sim.state.x[0, 2] - (-R + RADIUS - depth)) < 1e-3 * depth
    assert np.abs(sim.state.v[0]).max() < 1e-6


def test_moving_plane_piston_pushes_particle():
    # (0.1 s is 65,000 steps, taken in runs of steps: a moving plane wall advances in the
    # compiled loop; the particle starts 1.5 mm above the piston's face, so it is reached
    # after 0.03 s and carried for 0.07 s)
    piston = PlaneWall((0, 0, -0.02), (0, 0, 1), velocity=(0.0, 0.0, 0.05))
    sim = _sim([piston], (0.0, 0.0, 0.0))
    sim.add_particles([[0.0, 0.0, -0.02 + RADIUS + 1.5e-3]], RADIUS)
    sim.run(time=0.1)
    # the piston has moved 5 mm and carries the particle on its face
    assert sim.walls[0].point[2] == pytest.approx(-0.015, abs=1e-9 + 0.05 * sim.dt)
    assert sim.state.x[0, 2] > -0.015 + 0.9 * RADIUS


def test_gate_closes_orifice_then_opens_at_motion_start():
    """A disk gate filling the orifice of an annulus (a flat joint: no rim edge, so a particle
    on the seam feels one contact) drops away from motion_start on; the rim is an edge again
    and the particle falls through."""
    z = (0.0, 0.0, 1.0)
    plate = RevolvedWall.disk((0, 0, 0), z, 0.02, 3e-3)
    # (a moving surface of revolution takes one step per call from Python: the run is kept
    # short: rest by 0.01 s, the gate away from 0.012 s, the centre sphere through the
    # hole (a 2 mm fall, 20 ms) by 0.035 s)
    gate = RevolvedWall.disk((0, 0, 0), z, 3e-3, velocity=(0.0, 0.0, -0.5), motion_start=0.012)
    sim = _sim([plate, gate], (0.0, 0.0, -9.81))
    sim.add_particles([[3e-3, 0.0, RADIUS + 1e-4], [0.0, 0.0, RADIUS + 1e-4]], RADIUS)
    assert plate.rim_edges == (False, True) and gate.rim_edges == (True, False)
    sim.run(time=0.01)
    m = sim.state.mass[0]
    # both rest at depth m g / k_n; the one on the seam does not feel a double force
    assert np.allclose(sim.state.x[:, 2], RADIUS - m * 9.81 / 1.0e4, rtol=0, atol=1e-3 * RADIUS)
    assert gate.point == (0.0, 0.0, 0.0)
    sim.run(time=0.025)
    assert plate.rim_edges == (True, True)
    assert gate.point[2] < -0.004
    centre = sim.state.index_of_id[1]                 # memory may have been reordered
    assert sim.state.x[centre, 2] < -RADIUS           # the centre one fell through the hole


@njit
def _skips(x, r, wall):
    out = np.empty(x.shape[0], np.bool_)
    for k in range(x.shape[0]):
        out[k] = revolved_out_of_reach(x[k, 0], x[k, 1], x[k, 2], r, wall)
    return out


def _skip_walls():
    return [RevolvedWall.cylinder((1e-3, 0, 0), (0, 0.6, 0.8), 4e-3, 0.01, rim_edges=(True, True)),
            RevolvedWall.cone((0, 0, 0), (0, 1, 1), 1.5e-3, 6e-3, 0.01),
            RevolvedWall.disk((0, 0, 0.01), (0, 0, 1), 6e-3, 2e-3)]


def _around(wall, r, rng, n=4000):
    """Sphere centres around the wall: uniform in a box, and a quarter at a distance just
    under r from a random point of the surface (the skip test's edge cases)."""
    x = rng.uniform(-9e-3, 1.4e-2, size=(n, 3))
    m = n // 4
    u = np.asarray(wall.axis, float) / np.linalg.norm(wall.axis)
    e1, e2 = _frame(u)
    s = rng.uniform(0.0, 1.0, m)
    az = rng.uniform(0.0, 2 * math.pi, m)
    er = np.cos(az)[:, None] * e1 + np.sin(az)[:, None] * e2
    foot = (np.asarray(wall.point, float) + (wall.t0 + s * (wall.t1 - wall.t0))[:, None] * u
            + (wall.r0 + s * (wall.r1 - wall.r0))[:, None] * er)
    d = rng.normal(size=(m, 3))
    x[:m] = foot + r * (1 - 1e-9) * d / np.linalg.norm(d, axis=1)[:, None]
    return x


def _touching(wall, x):
    row = wall.row(0)
    return np.array([_contact(row, x[k], (0, 0, 0), (0, 0, 0), (0, 0, 0))[0] > 0.0
                     for k in range(x.shape[0])])


def test_revolved_skip_never_skips_a_touching_sphere_and_skips_most_others():
    """The particle pass skips a surface of revolution out of reach
    (:func:`revolved_out_of_reach`); a skipped sphere must be one the contact body finds no
    overlap with, or the skip would change the physics."""
    rng = np.random.default_rng(11)
    for wall in _skip_walls():
        x = _around(wall, RADIUS, rng)
        touching = _touching(wall, x)
        skipped = _skips(x, RADIUS, wall.row(0))
        assert touching.sum() > 500
        assert not np.any(touching & skipped)
        assert skipped[~touching].mean() > 0.5


def test_twin_a_skip_box_without_the_radius_skips_touching_spheres():
    """The same check catches a box that forgets the radius (reach ~0 instead of r)."""
    wall = _skip_walls()[0]
    x = _around(wall, RADIUS, np.random.default_rng(11))
    assert np.any(_touching(wall, x) & _skips(x, 1e-12, wall.row(0)))
