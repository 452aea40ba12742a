"""Silo discharge against Beverloo (issue 6): three orifices D0/d = 6, 8, 10 under one settled
bed of about 7,500 spheres (quick mode, about 2.5 minutes on two cores, the three discharges
running at once; full mode: D0/d = 6, 9, 12, 15 in a 40 d silo). Measured once, evaluated against the true and a perturbed answer.

Tolerances (justified in grainflow.cases.hopper): the rate within 15 % of Beverloo at C = 0.58,
k = 1.4 with the measured bulk density; the two halves of the fit window within 10 % of each
other (independence from fill height); the fitted C within 15 % of 0.58 and the fitted k in the
published range 1.3-2.9; the particle count balance exact at every step. (The fitted C, 0.533
in quick mode, lies below the published range 0.55-0.65: reported, not gated.)
"""

import os

import pytest

from grainflow.cases import hopper

pytestmark = pytest.mark.validation_run
"""Minutes of simulation: outside the default test run (``--validation``; CI runs it after the
default tests, .ci/run)."""

REPORT_DIR = os.environ.get("GRAINFLOW_VALIDATION_REPORT_DIR")
"""When set (CI: .ci/run), the hopper report of this run is written there, so CI checks the
`grainflow validate hopper --quick` report without running the case a second time."""


@pytest.fixture(scope="module")
def data(full_mode):
    measured = hopper.measure(quick=not full_mode)
    if REPORT_DIR:
        from grainflow.cases.report import write_report
        mode = "full" if full_mode else "quick"
        write_report({"hopper": hopper.evaluate(measured)}, REPORT_DIR, quick=not full_mode,
                     command=f"python -m pytest tests/validation/test_hopper.py ({mode} mode, "
                             f"the case of grainflow validate hopper --{mode})")
    return measured


def test_discharge_follows_beverloo(data):
    res = hopper.evaluate(data)
    assert res.passed, [(m.name, m.value, m.reference) for m in res.failures()]
    assert res.info["mass_balance_error_particles"] == 0
    assert 0.55 < res.info["bulk_solid_fraction"] < 0.65


@pytest.mark.parametrize("perturb", [0.3, 0.5])
def test_twin_rates_moved_away_from_beverloo_fail(data, perturb):
    """Rates moved 30 % (50 %) further from Beverloo fail every per-orifice Beverloo check and
    the fitted C (hopper.evaluate: the perturbation keeps each rate's side of the
    correlation; a plain +30 % factor can carry a rate 14 % below it into the band)."""
    twin = hopper.evaluate(data, perturb=perturb)
    beverloo = [m for m in twin.metrics if "vs Beverloo" in m.name]
    assert beverloo and all(not m.passed for m in beverloo)
    assert not [m for m in twin.metrics if m.name.startswith("fitted C")][0].passed
