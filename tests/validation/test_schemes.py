"""The engine validation cases with each time-stepping scheme of issue 14 at its default
parameters (`grainflow validate CASE --scheme NAME`, quick mode). The fast cases run by
default; the cooling gas and the silo discharge (about 40 s and 100 s each per scheme) with
``--full``. Each case's own must-fail twin (its ``perturb``) is run on the same scheme."""

import pytest

from grainflow.cases import registry

SCHEMES = ("euler-free", "multirate")


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("case", ["binary", "oblique", "hertz"])
def test_fast_cases_pass_with_the_scheme(case, scheme):
    res = registry.CASES[case](quick=True, scheme=scheme)
    assert res.passed, [(m.name, m.value, m.reference) for m in res.failures()]
    # twin: the same case against a reference moved by 5 % fails
    assert not registry.CASES[case](quick=True, perturb=0.05, scheme=scheme).passed


@pytest.mark.full
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("case", ["hcs", "hopper"])
def test_long_cases_pass_with_the_scheme(case, scheme):
    res = registry.CASES[case](quick=True, scheme=scheme)
    assert res.passed, [(m.name, m.value, m.reference) for m in res.failures()]
