"""The Müller et al. bubbling bed (issue 13), quick mode: 1.5 s of the coupled bed after its
settling (about 5 minutes on two cores), so outside the default test run: it runs with
``--muller`` (CI: .ci/run) or ``--full`` (full mode, 18 s). Measured once, evaluated against
the true and a perturbed answer.

Gates (grainflow.cases.muller): dp / (W/A) in [0.95, 1.08] (the issue's; MFIX-Exa's
regression value 1.032), the bed expanded (mean height over the settled bed's >= 1.02), no
particle lost, per-cell continuity residual <= 1e-6 U/h, gas volume balance 1e-8 of the inflow;
full mode adds the void-fraction and particle-velocity profiles against the MRI data."""

import os
import pickle

import numpy as np
import pytest

from grainflow.cases import muller

REPORT_DIR = os.environ.get("GRAINFLOW_VALIDATION_REPORT_DIR")
"""When set (CI), the report of this run is written there."""

pytestmark = pytest.mark.muller


@pytest.fixture(scope="module")
def data(full_mode):
    snapshots = []
    measured = muller.measure(quick=not full_mode,
                              on_block=lambda d: snapshots.append(pickle.dumps(d)))
    measured["snapshots"] = [pickle.loads(b) for b in snapshots]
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


def _whole_blocks_only(snapshot) -> bool:
    """Whether a measurement's window sums are its blocks' sums (every sample in a kept
    block; to 1e-12 relative, the rounding of summing in another order: one sample more is
    a change of order 1/count) and its sample count is theirs."""
    blocks = snapshot["blocks"]
    count = sum(n for _, n in blocks.values())
    return count == snapshot["n_avg"] and all(
        np.allclose(snapshot["sums"][k], sum(blocks[b][0][k] for b in sorted(blocks)),
                    rtol=1e-12, atol=0.0) for k in range(9))


def test_a_long_run_keeps_each_whole_block_as_it_goes(data):
    """measure(on_block=...) hands over the measurement at each block's end (make_report.py
    pickles it, so a failed run keeps it): one snapshot per block after the first, each
    made of whole blocks only, its blocks equal to the finished run's."""
    snaps = data["snapshots"]
    n_blocks = len(data["blocks"])
    assert len(snaps) == n_blocks - 1 >= 1
    for i, snap in enumerate(snaps):
        assert not snap["complete"] and snap["time"] < data["mode"]["t_end"]
        assert sorted(snap["blocks"]) == list(range(i + 1))
        assert _whole_blocks_only(snap)
        for b, (sums, n) in snap["blocks"].items():
            assert n == data["blocks"][b][1]
            assert all(np.array_equal(x, y) for x, y in zip(sums, data["blocks"][b][0]))
    assert data["complete"] and _whole_blocks_only(data)


def test_twin_a_snapshot_taken_after_the_next_sample_is_not_whole_blocks(data):
    """The twin: the same snapshot with the next block's first sample added to the window
    sums (a callback made after the accumulation) fails the whole-blocks check."""
    snap = data["snapshots"][0]
    late = dict(snap, sums=[x + y for x, y in zip(snap["sums"], data["blocks"][1][0])])
    assert not _whole_blocks_only(late)


def test_a_window_of_all_the_blocks_is_the_run_itself(data):
    """muller.window_data (make_report.py evaluates each 15 s window of a long run with it):
    over every block of the run, its window sums and counts are the run's own (to the
    rounding of summing blocks), its series the run's, so its pressure drop is the run's.
    Twin: the first block's sums alone are seen to differ by the same comparison."""
    blocks = muller._folded_blocks(data)
    nb = len(blocks)
    assert nb % 2 == 0 and sorted(blocks) == list(range(nb))
    w = muller.window_data(data, 0, nb)
    assert w["n_avg"] == data["n_avg"] == sum(w["counts"])
    assert all(np.allclose(x, y, rtol=1e-12, atol=0.0) for x, y in zip(w["sums"], data["sums"]))
    key = "bed pressure drop dp / (W/A)"
    assert ({m.name: m.value for m in muller.evaluate(w).metrics}[key]
            == {m.name: m.value for m in muller.evaluate(data).metrics}[key])
    assert not all(np.allclose(x, y, rtol=1e-12, atol=0.0)
                   for x, y in zip(blocks[0][0], data["sums"]))
    with pytest.raises(ValueError, match="even"):
        muller.window_data(data, 0, nb - 1)
