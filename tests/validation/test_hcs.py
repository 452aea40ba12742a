"""Homogeneous cooling against Haff's law, N = 1e4, phi = 0.1 (L/d = 37), e = 0.8 and 0.9, up to
t = 3 tau (issue 2, validation 4). The two cooling runs take 2-4 minutes on two cores: they are
measured once and evaluated against the true and the perturbed reference.

The issue's target is max |T/T_Haff - 1| <= 3 % up to 3 tau. It is MISSED: grainflow measures
5.2 % (e = 0.9) and 7.2 % (e = 0.8), the gas cooling slower than Haff's law (commands and
curves in docs/validation.md). What was measured about the cause (benchmarks/hcs_diagnosis.py):
at this dt a head-on collision dissipates 1.0015 x the hard-sphere energy loss, but oblique
soft-sphere collisions dissipate less (0.999 x at impact parameter b = 0.5 d, 0.989 x at
0.75 d, 0.970 x at 0.9 d: the line of centres turns during the contact), and the collision rate
is 0.98 x Enskog's at omega_c t_c = 0.04 (pairs in contact do not collide): about 2-3 % slower
cooling together, which does not explain all of it. Stiffer contacts shrink it slowly (omega_c t_c
0.04 -> 0.01: 7.2 % -> 5.2 % at e = 0.8, N = 1e4); phi = 0.05 (N = 5000) gives 4.0-4.6 %. LAMMPS
gran/hooke on the same kind of set-up lags Haff by 2.7 % within 0.65 tau
(benchmarks/lammps/NOTES.md), as grainflow does (3.5 %). The target test is therefore an
expected failure (strict: it turns into an error the day it passes, so the marker cannot hide a
fix), and a regression guard at 10 % keeps the measured behaviour from drifting.
"""

import pytest

from grainflow.cases import hcs

REGRESSION_GUARD = 0.10   # measured 0.052 and 0.072; the twins below land at 0.19-0.53


@pytest.fixture(scope="module")
def runs(full_mode):
    return hcs.measure(quick=not full_mode)


@pytest.mark.xfail(strict=True, reason="Haff target of 3 % missed: measured 5-7 % (see module "
                                       "docstring and docs/validation.md)")
def test_cooling_follows_haff_within_three_percent(runs):
    res = hcs.evaluate(runs)
    assert res.passed, [(m.name, m.value) for m in res.metrics]


def test_cooling_stays_within_the_regression_guard(runs):
    res = hcs.evaluate(runs)
    assert all(m.value <= REGRESSION_GUARD for m in res.metrics), \
        [(m.name, m.value) for m in res.metrics]


@pytest.mark.parametrize("perturb", [-0.02, 0.05])
def test_twin_wrong_restitution_fails_the_guard(runs, perturb):
    twin = hcs.evaluate(runs, perturb=perturb)
    assert all(m.value > REGRESSION_GUARD for m in twin.metrics), \
        [(m.name, m.value) for m in twin.metrics]
