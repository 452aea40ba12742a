"""Binary normal collision, LSD, pp and pw, e in {0.5, 0.8, 0.95, 1.0} (issue 2, validation 1).

The measured order of the symplectic Euler scheme is 1 for e < 1 (restitution and contact time),
and 3 for the restitution at e = 1; the case asserts order 1 +- 0.2 for e < 1 (pp)."""

import pytest

from grainflow.cases import binary


@pytest.fixture(scope="module")
def result():
    return binary.run()


def test_binary_collision_matches_exact_solution(result):
    assert result.passed, "\n".join(f"{m.name}: {m.value} vs {m.reference} (tol {m.tolerance})"
                                    for m in result.failures())


def test_error_falls_with_tcoll_ratio_at_first_order(result):
    for key, conv in result.curves["convergence"].items():
        if key.startswith("pp") and "e=1.0" not in key:
            assert abs(conv["order"] - 1.0) <= 0.2, (key, conv["order"])
            errs = conv["restitution_error"]
            assert errs[-1] < errs[0] / 20, (key, errs)    # 20x finer dt, about 20x smaller


@pytest.mark.parametrize("perturb", [0.02, -0.02])
def test_twin_two_percent_wrong_restitution_fails(perturb):
    twin = binary.run(perturb=perturb)
    assert not twin.passed
    wrong = [m for m in twin.failures() if "restitution" in m.name]
    assert len(wrong) >= 6
