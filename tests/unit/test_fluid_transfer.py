"""Particle-grid transfer (fluid/transfer.py) on the fluid grid (fluid/grid.py): deposition
conserves, interpolation is its adjoint, linear fields are interpolated exactly between cell
centres, walls fold weights back and periodic axes wrap them. Each check has a twin."""

import numpy as np
import pytest

import grainflow as gf
from grainflow.fluid.grid import FluidGrid
from grainflow.fluid.transfer import deposit, interpolate

CELLS = (4, 5, 3)


def grid(periodic=(True, False, False)):
    dom = gf.Domain((0.0, -1.0, 0.0), (0.4, 1.0, 0.3), periodic)
    return FluidGrid.over(dom, CELLS)


def spread(g, x, values):
    out = np.zeros(tuple(g.cells) + (values.shape[1],))
    deposit(x, values, g.lo, g.h, g.cells, g.periodic, out)
    return out


def sample(g, x, field):
    out = np.empty((x.shape[0], field.shape[3]))
    interpolate(x, field, g.lo, g.h, g.cells, g.periodic, out)
    return out


def points(g, n=500, seed=2):
    """Random positions over the whole box, walls and periodic faces included."""
    rng = np.random.default_rng(seed)
    x = g.lo + rng.random((n, 3)) * (g.hi - g.lo)
    x[:10] = g.lo                                # on the corners and faces
    x[10:20] = g.hi
    return x


def test_bad_cells_are_refused_with_the_key():
    dom = gf.Domain((0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="fluid.cells"):
        FluidGrid.over(dom, (4, 0, 3))
    with pytest.raises(ValueError, match="fluid.cells"):
        FluidGrid.over(dom, (4.5, 2, 3))


@pytest.mark.parametrize("periodic", [(True, False, False), (False, False, False),
                                      (True, True, True)])
def test_deposition_conserves_what_it_spreads(periodic):
    g = grid(periodic)
    x = points(g)
    values = np.random.default_rng(4).random((x.shape[0], 2))
    out = spread(g, x, values)
    np.testing.assert_allclose(out.sum(axis=(0, 1, 2)), values.sum(axis=0), rtol=1e-12)
    # twin: the same sum with one particle left out differs by that particle's value
    short = spread(g, x[1:], values[1:])
    assert abs(short.sum(axis=(0, 1, 2))[0] - values[:, 0].sum()) > 0.5 * values[0, 0]


def test_interpolation_is_the_adjoint_of_deposition():
    g = grid()
    x = points(g)
    a = np.random.default_rng(5).random((x.shape[0], 1))
    f = np.random.default_rng(6).random(tuple(g.cells) + (1,))
    lhs = float((a * sample(g, x, f)).sum())
    rhs = float((spread(g, x, a) * f).sum())
    assert lhs == pytest.approx(rhs, rel=1e-12)
    # twin: against a different field the two sides differ
    assert lhs != pytest.approx(float((spread(g, x, a) * f[::-1]).sum()), rel=1e-6)


def test_linear_fields_are_exact_between_centres_and_walls_hold_the_first_centre():
    g = grid((False, False, False))
    cx, cy, cz = (g.centres(a) for a in range(3))
    gx, gy, gz = np.meshgrid(cx, cy, cz, indexing="ij")
    slope = np.array([2.0, -1.0, 3.0])
    f = (1.0 + slope[0] * gx + slope[1] * gy + slope[2] * gz)[..., None]
    rng = np.random.default_rng(7)
    first = np.array([cx[0], cy[0], cz[0]])
    last = np.array([cx[-1], cy[-1], cz[-1]])
    x = first + rng.random((200, 3)) * (last - first)       # between the outer centres
    exact = 1.0 + x @ slope
    np.testing.assert_allclose(sample(g, x, f)[:, 0], exact, rtol=0, atol=1e-12)
    # beyond the first centre, next to the wall at lo: the first centre's value (fold-back)
    near = x.copy()
    near[:, 0] = g.lo[0] + 0.25 * g.h[0]
    held = 1.0 + np.column_stack([np.full(200, cx[0]), x[:, 1:]]) @ slope
    np.testing.assert_allclose(sample(g, near, f)[:, 0], held, rtol=0, atol=1e-12)
    # twin: that is not the linear extrapolation to the particle's position
    gap = slope[0] * 0.25 * g.h[0]                      # slope x distance to the centre
    assert np.abs(sample(g, near, f)[:, 0] - (1.0 + near @ slope)).min() > 0.5 * gap


def test_a_particle_at_a_centre_fills_one_cell_and_a_periodic_face_wraps():
    g = grid((True, False, False))
    centre = np.array([[g.centres(0)[1], g.centres(1)[2], g.centres(2)[0]]])
    out = spread(g, centre, np.ones((1, 1)))
    assert out[1, 2, 0, 0] == pytest.approx(1.0, abs=1e-12) and out.sum() == pytest.approx(1.0)
    # on the periodic face x = lo: half to the first cell, half to the last (it wraps)
    face = centre.copy()
    face[0, 0] = g.lo[0]
    out = spread(g, face, np.ones((1, 1)))
    assert out[0, 2, 0, 0] == pytest.approx(0.5) and out[-1, 2, 0, 0] == pytest.approx(0.5)
    # twin: on the wall y = lo (not periodic) everything stays in the first row of cells
    wall = centre.copy()
    wall[0, 1] = g.lo[1]
    out = spread(g, wall, np.ones((1, 1)))
    assert out[1, 0, 0, 0] == pytest.approx(1.0) and out[1, -1, 0, 0] == 0.0
