"""Drag laws (physics/drag.py) against closed forms that do not share their code: Stokes drag,
Ergun's packed-bed pressure drop (Ergun 1952), the Gidaspow blend's midpoint and the
Schiller-Naumann branch point. Each check has a twin that must fail."""

import math

import pytest

from grainflow.physics import drag

RHO, MU, D = 1.2, 1.8e-5, 1.0e-3           # air, a 1 mm grain
STOKES = 18.0 * MU / D ** 2                 # beta/phi of F = 3 pi mu d (u - v)
LAWS = list(drag.DRAG_LAWS.values())


def beta(law, eps, slip):
    return drag.drag_coefficient(law, eps, RHO, MU, D, slip)


@pytest.mark.parametrize("law", LAWS)
def test_every_law_tends_to_stokes_drag_for_a_lone_sphere(law):
    """eps = 1 - 1e-9, Re = 1e-5: within 1 % of 18 mu / d^2 (Gidaspow's blend keeps 0.6 % of
    Ergun's weight at eps = 1: the largest departure); zero slip is finite."""
    slip = 1e-5 * MU / (RHO * D)
    assert beta(law, 1.0 - 1e-9, slip) == pytest.approx(STOKES, rel=1e-2)
    assert math.isfinite(beta(law, 0.5, 0.0)) and beta(law, 0.5, 0.0) > 0.0
    # twin: the same check against twice the Stokes drag fails
    assert beta(law, 1.0 - 1e-9, slip) != pytest.approx(2.0 * STOKES, rel=1e-2)


def ergun_pressure_gradient(eps, superficial):
    """Ergun (1952): dp/L [Pa/m] of a packed bed at superficial velocity U [m/s]."""
    phi = 1.0 - eps
    return (150.0 * phi ** 2 * MU * superficial / (eps ** 3 * D ** 2)
            + 1.75 * phi * RHO * superficial ** 2 / (eps ** 3 * D))


def bed_pressure_gradient(law, eps, slip, ergun_150=150.0):
    """dp/L [Pa/m] a law gives in a fixed bed: the gas momentum balance eps grad p = beta du
    (drag only; the particles carry the rest), so dp/L = phi (beta/phi) |du| / eps."""
    value = beta(law, eps, slip)
    if ergun_150 != 150.0:                  # the twin: Ergun's viscous constant changed
        value += (ergun_150 - 150.0) * (1.0 - eps) * MU / (eps * D ** 2)
    return (1.0 - eps) * value * slip / eps


@pytest.mark.parametrize("slip", [1e-3, 0.05, 1.0])
def test_gidaspow_in_a_packed_bed_gives_ergun_pressure_drop(slip):
    eps = 0.4                               # psi = 0.3 % (atan blend): Ergun's branch
    expected = ergun_pressure_gradient(eps, eps * slip)
    assert bed_pressure_gradient(drag.DRAG_GIDASPOW, eps, slip) == pytest.approx(expected,
                                                                                 rel=5e-3)
    # twin: Ergun's 150 replaced by 180 (BVK's low-Re value) is seen
    assert (bed_pressure_gradient(drag.DRAG_GIDASPOW, eps, slip, ergun_150=180.0)
            != pytest.approx(expected, rel=5e-3))


def test_bvk_is_about_twenty_percent_above_ergun_at_low_reynolds_number():
    """Beetstra et al. (2007) fitted 180 where Ergun has 150 (10 phi / eps^2 x 18): in a packed
    bed at Re = 0.01 BVK's pressure drop is 1.1-1.3 x Ergun's (1.21 by the formulas)."""
    eps = 0.4
    slip = 0.01 * MU / (eps * RHO * D)
    ratio = (bed_pressure_gradient(drag.DRAG_BVK, eps, slip)
             / ergun_pressure_gradient(eps, eps * slip))
    # the expected ratio written out from the paper's F (Re term included) and Ergun's two
    # terms at this slip: 1.21; the code's drag.bvk must give it to 1e-9
    phi, re = 1.0 - eps, eps * RHO * D * slip / MU
    f = (10.0 * phi / eps ** 2 + eps ** 2 * (1.0 + 1.5 * math.sqrt(phi))
         + 0.413 * re / (24.0 * eps ** 2) * (1.0 / eps + 3.0 * eps * phi + 8.4 * re ** -0.343)
         / (1.0 + 10.0 ** (3.0 * phi) * re ** (-(1.0 + 4.0 * phi) / 2.0)))
    expected = 18.0 * eps * f / (150.0 * phi / eps + 1.75 * RHO * slip * D / MU)
    assert ratio == pytest.approx(expected, rel=1e-9)
    assert 1.1 < ratio < 1.3
    # twin: BVK's F read as the total force (drag = F / eps, the confusion VALIDATION.md
    # section 7 warns of) gives 3 x Ergun and fails
    assert not 1.1 < ratio / eps < 1.3


def test_gidaspow_is_the_mean_of_ergun_and_wen_yu_at_the_switch():
    args = (drag.GIDASPOW_SWITCH, RHO, MU, D, 0.3)
    mean = 0.5 * (drag.ergun(*args) + drag.wen_yu(*args))
    assert drag.gidaspow(*args) == pytest.approx(mean, rel=1e-12)
    assert drag.gidaspow(*args) != pytest.approx(drag.wen_yu(*args), rel=1e-2)   # twin


def test_schiller_naumann_branches_meet_at_re_1000_and_wen_yu_adds_eps_to_the_minus_2_65():
    below, above = drag.cd_re_sphere(1000.0), drag.cd_re_sphere(1000.0 + 1e-9)
    assert above == pytest.approx(below, rel=5e-3)
    eps, slip = 0.7, 0.4
    ratio = beta(drag.DRAG_WEN_YU, eps, slip) / beta(drag.DRAG_SCHILLER_NAUMANN, eps, slip)
    assert ratio == pytest.approx(eps ** -2.65, rel=1e-12)
    assert ratio != pytest.approx(eps ** -1.65, rel=1e-2)   # twin: one factor eps lost


def test_tgs_drag_only_is_eps_times_its_total_force_at_its_published_form():
    """At phi = 0.3, Re = 20: 18 mu eps^2 F / d^2 with F evaluated by hand from the
    published terms (1 + 0.15 Re^0.687) / eps^3 + 5.81 phi / eps^3 + 0.48 phi^(1/3) / eps^4
    + phi^3 Re (0.95 + 0.61 phi^3 / eps^2)."""
    eps, re = 0.7, 20.0
    phi = 1.0 - eps
    slip = re * MU / (eps * RHO * D)
    terms = [(1 + 0.15 * re ** 0.687) / eps ** 3, 5.81 * phi / eps ** 3,
             0.48 * phi ** (1 / 3) / eps ** 4, phi ** 3 * re * (0.95 + 0.61 * phi ** 3 / eps ** 2)]
    total = sum(terms)
    assert beta(drag.DRAG_TGS, eps, slip) == pytest.approx(STOKES * eps ** 2 * total, rel=1e-12)
    # twin: the total force (no factor eps) is not what the law returns
    assert beta(drag.DRAG_TGS, eps, slip) != pytest.approx(STOKES * eps * total, rel=1e-2)
