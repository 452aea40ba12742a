"""The background measurements of the test session (tests/background.py)."""

import pytest

import background


def test_an_unstarted_measurement_has_no_result():
    assert background.result("never-started") is None


def test_a_failing_background_measurement_raises_with_its_error():
    background.start("broken", "no_such_case", quick=True)
    with pytest.raises(RuntimeError, match="no_such_case"):
        background.result("broken")
