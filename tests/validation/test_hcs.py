"""Homogeneous cooling against Haff's law, N = 1e4, phi = 0.1, e = 0.8 and 0.9 (issue 2,
validation 4). The two cooling runs take about 2-4 minutes on two cores: they are measured once
and evaluated against the true and the perturbed reference."""

import pytest

from grainflow.cases import hcs


@pytest.fixture(scope="module")
def runs(full_mode):
    return hcs.measure(quick=not full_mode)


def test_cooling_follows_haff_within_three_percent(runs):
    res = hcs.evaluate(runs)
    assert res.passed, [(m.name, m.value) for m in res.metrics]


@pytest.mark.parametrize("perturb", [0.02, -0.02])
def test_twin_two_percent_wrong_restitution_fails(runs, perturb):
    twin = hcs.evaluate(runs, perturb=perturb)
    assert all(not m.passed for m in twin.metrics)
