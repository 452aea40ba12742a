"""The Müller et al. bubbling bed (issue 13), quick mode: 1.5 s of the coupled bed after its
settling (about 5 minutes on two cores), so outside the default test run: it runs with
``--muller`` (CI: .ci/run) or ``--full`` (full mode, 18 s). Measured once, evaluated against
the true and a perturbed answer.

Gates (grainflow.cases.muller): dp / (W/A) in [0.95, 1.08] (the issue's; MFIX-Exa's
regression value 1.032), the bed expanded (mean height over the settled bed's >= 1.02), no
particle lost, per-cell continuity residual <= 1e-6 U/h, gas volume balance 1e-8 of the inflow;
full mode adds the void-fraction and particle-velocity profiles against the MRI data."""

import os

import pytest

from grainflow.cases import muller

REPORT_DIR = os.environ.get("GRAINFLOW_VALIDATION_REPORT_DIR")
"""When set (CI), the report of this run is written there."""

pytestmark = pytest.mark.muller


@pytest.fixture(scope="module")
def data(full_mode):
    measured = muller.measure(quick=not full_mode)
    if REPORT_DIR:
        from grainflow.cases.report import write_report
        mode = "full" if full_mode else "quick"
        write_report({"muller": muller.evaluate(measured)}, REPORT_DIR, quick=not full_mode,
                     command=f"python -m pytest tests/validation/test_muller.py --muller "
                             f"({mode} mode, the case of grainflow validate muller --{mode})")
    return measured


def test_bubbling_bed_pressure_drop_expansion_and_budgets(data):
    res = muller.evaluate(data)
    assert res.passed, [(m.name, m.value, m.reference) for m in res.failures()]


def test_twin_a_pressure_drop_ten_percent_low_fails(data):
    twin = muller.evaluate(data, perturb=-0.10)
    failed = {m.name for m in twin.failures()}
    assert "bed pressure drop dp / (W/A)" in failed
