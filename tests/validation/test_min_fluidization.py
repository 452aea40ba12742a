"""Minimum fluidization of the Müller particles (issue 13, test 4): a quarter of the bed in a
column periodic in x and z, the gas ramped from 0 to 0.6 m/s over 0.8 s (about a minute on
two cores; with the bubbling bed behind ``--muller``, in CI). The plateau pressure drop lies
within 5 % of the bed's weight per area W/A; U_mf (where the fixed bed's dp(U) meets the
plateau) within 10 % of Ergun's at the measured eps_mf and within 25 % of Wen-Yu's
correlation (0.338 m/s). Each with a twin."""

import pytest

from grainflow.cases import muller

pytestmark = pytest.mark.muller


@pytest.fixture(scope="module")
def point():
    return muller.fluidization_point(muller.minimum_fluidization())


def test_plateau_pressure_drop_is_the_bed_weight(point):
    wa = point["weight_per_area"]
    assert abs(point["plateau"] - wa) <= 0.05 * wa


def test_twin_plateau_against_a_weight_six_percent_heavier_fails(point):
    wa = 1.06 * point["weight_per_area"]
    assert abs(point["plateau"] - wa) > 0.05 * wa


def test_minimum_fluidization_velocity_is_ergun_and_wen_yu(point):
    ergun = muller.ergun_minimum_fluidization(point["eps_mf"])
    assert abs(point["u_mf"] - ergun) <= 0.10 * ergun
    wen_yu = muller.wen_yu_minimum_fluidization()
    assert abs(wen_yu - 0.338) < 0.001
    assert abs(point["u_mf"] - wen_yu) <= 0.25 * wen_yu


def test_twin_ergun_at_a_gas_fraction_three_points_higher_fails(point):
    # U_mf grows steeply with eps (eps^3 in Ergun): three points more is about 20 % more
    ergun = muller.ergun_minimum_fluidization(point["eps_mf"] + 0.03)
    assert abs(point["u_mf"] - ergun) > 0.10 * ergun
