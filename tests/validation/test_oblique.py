"""Oblique impact on a wall, mu = 0.092, e = 1, 5-85 deg (issue 2, validation 3)."""

import pytest

from grainflow.cases import oblique


def _quick_or_full(full_mode):
    return not full_mode


def test_oblique_impact_matches_mfix_and_rigid_body(full_mode):
    res = oblique.run(quick=not full_mode)
    assert res.passed, [(m.name, m.value, m.reference, m.tolerance) for m in res.failures()]
    names = {m.name for m in res.metrics}
    assert any("rigid body" in n for n in names) and any("autotest" in n for n in names)


@pytest.mark.parametrize("perturb", [0.1, -0.1])
def test_twin_wrong_friction_fails(perturb):
    twin = oblique.run(perturb=perturb)
    assert not twin.passed
    assert any("rigid body" in m.name for m in twin.failures())
