"""Issue 10/11: the structure part of the nu-gap bound - in the model's own units, and
only for a residual that is coloured beyond the sampling error of its colour estimate."""

from __future__ import annotations

import numpy as np
import pytest

from identification.identify import identify
from identification.models import Model
from identification.synthetic import relay_experiment
from identification.uncertainty import (
    STRUCTURE,
    Z_WHITE,
    Uncertainty,
    chordal_scale,
    structure_term,
    white_tolerance,
)

LAG3 = ([1.0], [1000.0, 300.0, 30.0, 1.0], 1.0)  # e^{-s}/(1 + 10 s)^3: no SOTD is exact


def _unc(inflation: float, samples: int) -> Uncertainty:
    return Uncertainty(["a0"], np.zeros(1), np.zeros((1, 1)), inflation, samples)


def test_chordal_scale_is_one_where_the_gain_crosses_one_and_small_for_a_small_gain():
    assert chordal_scale(Model((1.0,), (1.0, 1.0), 0.5, "fotd")) == pytest.approx(1.0, abs=1e-3)
    assert chordal_scale(Model((1.0,), (1.0, 0.0), 0.5, "fotd")) == pytest.approx(1.0, abs=1e-3)
    k = 0.04  # the double tank's order of magnitude, m/V
    assert chordal_scale(Model((k,), (1.0, 1.0), 0.0, "fotd")) == pytest.approx(
        2 * k / (1 + k * k), rel=1e-6)


def test_white_tolerance_shrinks_with_the_record_length():
    assert white_tolerance(450) == pytest.approx(Z_WHITE * np.sqrt(16 / 3) * 450 ** -0.25)
    assert white_tolerance(10_000) < white_tolerance(450) < white_tolerance(100)
    assert white_tolerance(1) == float("inf")


def test_no_structure_part_for_a_residual_white_within_its_sampling_error():
    nominal = Model((1.0,), (1.0, 1.0), 0.5, "fotd")
    tau = white_tolerance(450)
    assert structure_term(_unc(1.0, 450), nominal) == 0.0
    assert structure_term(_unc(1.0 + 0.9 * tau, 450), nominal) == 0.0
    f = 6.0
    assert structure_term(_unc(f, 450), nominal) == pytest.approx(
        STRUCTURE * (1 - (1 + tau) / f) * chordal_scale(nominal))


def test_structure_part_of_a_coloured_residual_is_measured_in_the_model_units():
    # the same third-order process with its output in units 25 x larger (gain 0.04):
    # the same relative misfit is a 25 x smaller chordal error, and the bound says so
    unit = relay_experiment(*LAG3, h=0.5, design="Rel2Ch0", noise_sigma=0.002, seed=3)
    small = ([0.04], LAG3[1], LAG3[2])
    scaled = relay_experiment(*small, h=0.5, design="Rel2Ch0", noise_sigma=0.002 * 0.04, seed=3)
    r1 = identify(unit, true_model=LAG3, with_bode=False)
    r2 = identify(scaled, true_model=small, with_bode=False)
    u1 = r1["models"][r1["best"]]["uncertainty"]
    u2 = r2["models"][r2["best"]]["uncertainty"]
    assert u1["structure_part"] > 0  # a coloured residual: the SOTD is not the process
    assert u2["chordal_scale"] < 0.1 * u1["chordal_scale"]
    assert u2["structure_part"] < 0.2 * u1["structure_part"]
    for r in (r1, r2):  # and both still cover the truth
        m = r["models"][r["best"]]
        assert m["nugap"] <= m["uncertainty"]["nugap_bound"]


def test_certainty_threshold_scales_with_the_plant_gain_in_its_units():
    from identification.identify import CERTAIN_THRESHOLD, certainty

    unit = Model((1.0,), (1.0, 1.0), 0.5, "fotd")
    small = Model((0.03,), (1.0, 1.0), 0.5, "fotd")  # 0.03 m/V: |P| < 1 everywhere
    assert certainty("fotd", 0.05, unit)["certain"] is True
    c = certainty("fotd", 0.05, small)
    # 0.05 is most of the chordal distance any model of this small gain can have
    assert c["certain"] is False
    assert c["threshold"] == pytest.approx(CERTAIN_THRESHOLD * 2 * 0.03 / (1 + 0.03**2))
    assert certainty("fotd", 0.5 * c["threshold"], small)["certain"] is True
