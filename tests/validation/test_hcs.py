"""Homogeneous cooling against Haff's law (issue 2, validation 4): frictionless LSD, phi = 0.05,
N = 6000 (L/d = 39.8), up to t = 3 tau, within 3 %. Default run: e = 0.8 (the case closer to the
limit); with --full also e = 0.9 and a second random fill of each (the default test run must
stay well under 15 minutes on two cores, and each cooling run takes 2-2.5 minutes). The runs
are measured once and evaluated against the true and the perturbed reference.

Contacts are stiff (omega_c t_c = 0.005): soft spheres cool slower than Haff's hard-sphere law
by an amount that grows with omega_c t_c (4.6 % at 0.02, 7.1 % at phi = 0.1 and 0.04) and is
larger at phi = 0.1 (5.2 % at 0.01, e = 0.8), so the case uses the dilute end of the issue's
range (measurements: benchmarks/hcs_diagnosis.py, docs/validation.md).
"""

import pytest

from grainflow.cases import hcs

pytestmark = pytest.mark.validation_run
"""Minutes of simulation: outside the default test run (``--validation``; CI runs it after the
default tests, .ci/run)."""


@pytest.fixture(scope="module")
def runs(full_mode):
    """The measurement started in the background at collection (tests/conftest.py,
    tests/background.py: the same call in another process), else measured here."""
    import background
    measured = background.result("hcs")
    return measured if measured is not None else hcs.measure(quick=not full_mode)


def test_cooling_follows_haff_within_three_percent(runs):
    res = hcs.evaluate(runs)
    assert res.passed, [(m.name, m.value) for m in res.metrics]


@pytest.mark.parametrize("perturb", [0.02, -0.02])
def test_twin_two_percent_wrong_restitution_fails(runs, perturb):
    twin = hcs.evaluate(runs, perturb=perturb)
    assert all(not m.passed for m in twin.metrics), [(m.name, m.value) for m in twin.metrics]
