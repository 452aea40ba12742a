"""The diffusion filter (fluid/filter.py): conservative, symmetric, and a point value spreads
to the Gaussian of the requested full width at half maximum. Each check has a twin."""

import math

import numpy as np
import pytest

from grainflow.fluid.filter import diffusion_filter

H = np.array([0.01, 0.01, 0.02])


def point(shape, at):
    f = np.zeros(shape + (1,))
    f[at] = 1.0
    return f


def variance(f, axis, h):
    """Variance [m^2] of a non-negative field along one axis (offsets from the source cell)."""
    profile = f.sum(axis=tuple(a for a in range(4) if a != axis))
    n = profile.shape[0]
    offset = (np.arange(n) - n // 2) * h
    return float((profile * offset ** 2).sum() / profile.sum())


def test_a_point_value_spreads_to_the_gaussian_of_the_requested_width():
    width = 0.06                                   # 6 cells of 1 cm along x and y, 3 along z
    shape = (64, 64, 32)
    f = diffusion_filter(point(shape, (32, 32, 16, 0)), H, (True, True, True), width)
    sigma2 = width ** 2 / (8.0 * math.log(2.0))    # FWHM = 2 sqrt(2 ln 2) sigma
    for axis in range(3):
        assert variance(f, axis, H[axis]) == pytest.approx(sigma2, rel=1e-9)
    assert f.min() >= 0.0
    # twin: a 10 % wider filter has a variance 21 % larger
    wider = diffusion_filter(point(shape, (32, 32, 16, 0)), H, (True, True, True), 1.1 * width)
    assert variance(wider, 0, H[0]) != pytest.approx(sigma2, rel=1e-2)


@pytest.mark.parametrize("periodic", [(True, False, False), (False, False, False)])
def test_the_filter_keeps_the_total_and_is_symmetric(periodic):
    rng = np.random.default_rng(1)
    a, b = rng.random((2, 6, 5, 4, 1))
    fa = diffusion_filter(a, H, periodic, 0.03)
    fb = diffusion_filter(b, H, periodic, 0.03)
    assert fa.sum() == pytest.approx(a.sum(), rel=1e-12)          # walls: zero flux
    assert float((fa * b).sum()) == pytest.approx(float((a * fb).sum()), rel=1e-12)
    # twins: the filter changes the field, and a one-sided (asymmetric) edit is seen
    assert not np.allclose(fa, a)
    skewed = fa.copy()
    skewed[0] += 0.01 * skewed[1]
    assert float((skewed * b).sum()) != pytest.approx(float((a * fb).sum()), rel=1e-6)


def test_zero_width_is_the_identity_and_a_bad_width_names_the_key():
    a = np.random.default_rng(2).random((3, 3, 3, 2))
    np.testing.assert_array_equal(diffusion_filter(a, H, (True,) * 3, 0.0), a)
    with pytest.raises(ValueError, match="fluid.filter_width"):
        diffusion_filter(a, H, (True,) * 3, -0.01)
