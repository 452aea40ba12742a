"""The hopper case's discharges run in separate processes (cases/hopper.measure): a run there
gives exactly what it gives in the calling process, and a failing one says so."""

import numpy as np
import pytest

from grainflow.cases import hopper


@pytest.fixture(scope="module")
def small_bed():
    return hopper.settle(8.0, 6.0, threads=1, max_tau=6.0)


def _job(bed, orifice_d):
    return (bed, 8.0, orifice_d, 4.0, 1, "euler")


def test_a_discharge_in_its_own_process_equals_one_in_this_process(small_bed):
    here = hopper.discharge(*_job(small_bed, 5.0))
    there = hopper._discharge_in_subprocess(_job(small_bed, 5.0))
    assert here["removed_count"] > 0
    assert here.keys() == there.keys()
    for key, value in here.items():
        np.testing.assert_array_equal(np.asarray(there[key]), np.asarray(value), err_msg=key)
    # twin: another orifice discharges differently (the comparison above can fail)
    other = hopper._discharge_in_subprocess(_job(small_bed, 3.0))
    assert not np.array_equal(other["mass"], here["mass"])


def test_a_failing_discharge_process_raises_with_its_error(small_bed):
    bad = (small_bed, 8.0, 4.0, 2.0, 1, "no-such-scheme")
    with pytest.raises(RuntimeError, match="failed in its process"):
        hopper._discharge_in_subprocess(bad)
