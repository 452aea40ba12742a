"""Binary Hertz collision: peak force, max overlap, contact time within 1 % (issue 2, validation 2)."""

import pytest

from grainflow.cases import hertz


def test_hertz_collision_within_one_percent():
    res = hertz.run()
    assert res.passed, [(m.name, m.value, m.reference) for m in res.failures()]


@pytest.mark.parametrize("perturb", [0.05, -0.05])
def test_twin_wrong_modulus_fails(perturb):
    twin = hertz.run(perturb=perturb)
    assert len(twin.failures()) == 6
