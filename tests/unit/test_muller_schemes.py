"""The verdict logic of benchmarks/muller_schemes.py (issue 13's scheme comparison): the noise
floor from the nudged Euler realizations, a scheme as accurate as the reference within twice
that floor; the twin: a scheme whose profile is off by more is not."""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks"))
import muller_schemes as M  # noqa: E402


def _run(scheme, nudge, dp, shift, wall=10.0):
    bins = [0.4 + 0.01 * k for k in range(22)]
    obs = {"dp_over_wa": dp, "expansion": 1.2, "void_16.4": [b + shift for b in bins],
           "void_31.2": bins, "velocity_19.9": [0.0] * 22}
    return {"scheme": scheme, "nudge": nudge, "wall_s": wall, "observables": obs}


def test_a_scheme_within_twice_the_noise_floor_is_as_accurate():
    runs = [_run("euler", 0.0, 1.00, 0.0), _run("euler", 1e-9, 1.01, 0.002),
            _run("multirate", 0.0, 0.985, 0.0035, wall=20.0)]
    out = M.compare(runs)
    assert out["noise_floor"]["dp_over_wa"] == pytest.approx(0.01)
    assert out["noise_floor"]["void_16.4"] == pytest.approx(0.002)
    verdict = out["schemes"]["multirate"]
    assert verdict["as_accurate"] is True and verdict["speedup_wall"] == pytest.approx(0.5)
    # twin: the profile off by more than twice the floor
    runs[2] = _run("multirate", 0.0, 0.985, 0.0045, wall=20.0)
    assert M.compare(runs)["schemes"]["multirate"]["as_accurate"] is False
    # no realization: no verdict
    assert M.compare([runs[0], runs[2]])["schemes"]["multirate"]["as_accurate"] is None
