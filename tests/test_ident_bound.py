"""The structure part of the nu-gap bound - in the model's own units, and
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
    # the paper's three structures: none of them is the third-order process
    three = ("fotd", "sotd", "soztd")
    r1 = identify(unit, models=three, true_model=LAG3, with_bode=False)
    r2 = identify(scaled, models=three, true_model=small, with_bode=False)
    u1 = r1["models"][r1["best"]]["uncertainty"]
    u2 = r2["models"][r2["best"]]["uncertainty"]
    assert u1["structure_part"] > 0  # a coloured residual: the SOTD is not the process
    assert u2["chordal_scale"] < 0.1 * u1["chordal_scale"]
    assert u2["structure_part"] < 0.2 * u1["structure_part"]
    for r in (r1, r2):  # and both still cover the truth
        m = r["models"][r["best"]]
        assert m["nugap"] <= m["uncertainty"]["nugap_bound"]


def test_certainty_threshold_scales_with_the_plant_gain_in_its_units():
    from identification.certainty import CERTAIN_THRESHOLD, certainty

    unit = Model((1.0,), (1.0, 1.0), 0.5, "fotd")
    small = Model((0.03,), (1.0, 1.0), 0.5, "fotd")  # 0.03 m/V: |P| < 1 everywhere
    assert certainty("fotd", 0.05, unit)["certain"] is True
    c = certainty("fotd", 0.05, small)
    # 0.05 is most of the chordal distance any model of this small gain can have
    assert c["certain"] is False
    assert c["threshold"] == pytest.approx(CERTAIN_THRESHOLD * 2 * 0.03 / (1 + 0.03**2))
    assert certainty("fotd", 0.5 * c["threshold"], small)["certain"] is True


def test_a_rival_that_fits_as_well_but_lies_far_away_makes_the_answer_uncertain():
    from identification.certainty import certainty

    unit = Model((1.0,), (1.0, 1.0), 0.5, "fotd")
    near = certainty("fotd", 0.03, unit, ("sotd", 0.001))
    assert near["certain"] is True and near["rival"] == "sotd"
    far = certainty("fotd", 0.03, unit, ("sotd", 0.22))
    assert far["certain"] is False and far["rival_distance"] == pytest.approx(0.22)
    assert "sotd" in far["reason"] and "does not decide" in far["reason"]
    # a bound above the threshold is uncertain for its own reason, which names its cause
    assert "bound" in certainty("fotd", 0.3, unit, ("sotd", 0.001))["reason"]
    coloured = certainty("fotd", 0.3, unit, None,
                         {"variance_part": 0.01, "structure_part": 0.29, "inflation": 20.0})
    assert "coloured" in coloured["reason"] and "20" in coloured["reason"]
    spread = certainty("fotd", 0.3, unit, None,
                       {"variance_part": 0.3, "structure_part": 0.0, "inflation": 1.0})
    assert "longer experiment" in spread["reason"]


def _batch_record(index: int) -> dict:
    import math

    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import run_experiment

    entry = amigo_batch()[index - 1]
    tu = 2 * math.pi / entry.process().ultimate()[1]
    params = {"relay_amplitude": 1.0, "noise_samples": 100, "hysteresis_factor": 3.0,
              "timeout": 200 * tu, "design": "Rel2Ch0", "gamma": 2.0}
    exp, _ = run_experiment(index, entry.h, 0.01, 0, params, classic=False,
                            max_time=220 * tu)
    exp["true_model"] = [list(entry.num), list(entry.den), entry.delay]
    return exp


def test_near_pure_delay_fotd_is_not_called_certain_when_the_sotd_disagrees():
    # batch process 22, e^{-s}/(1 + 0.01 s)^2: the FOTD and the SOTD fit the record equally
    # well; BIC takes the FOTD, whose own bound (~0.045) is small, while its true nu-gap is
    # ~0.2 (the SOTD, 0.22 away from it, is nearly the truth). Certain was wrong here.
    from identification.identify import identify

    res = identify(_batch_record(22), with_bode=False)
    cert = res["certainty"]
    unc = res["models"]["fotd"]["uncertainty"]
    assert res["best"] == "fotd"
    assert unc["variance_part"] + unc["structure_part"] <= cert["threshold"]  # its own: small
    assert cert["certain"] is False and cert["rival"] == "sotd"
    assert cert["rival_distance"] > cert["threshold"]
    # the bound is raised to the rival's distance: certain <=> bound <= threshold still
    assert unc["rival_part"] == cert["rival_distance"] == cert["nugap_bound"]
    assert unc["nugap_bound"] == cert["nugap_bound"] > cert["threshold"]


def test_a_first_order_process_stays_certain_its_sotd_collapses_onto_the_fotd():
    from identification.identify import identify

    res = identify(_batch_record(14), with_bode=False)  # P1, e^{-s}/(1 + 8 s)
    cert = res["certainty"]
    assert res["best"] == "fotd" and cert["certain"] is True
    assert cert["rival"] == "sotd" and cert["rival_distance"] < 0.01


# --- the covariance: a Newey-West sandwich on the scores ---

def _ar1(rho: float, n: int, seed: int) -> np.ndarray:
    from scipy.signal import lfilter

    e = np.random.default_rng(seed).standard_normal(n + 500)
    return lfilter([1.0], [1.0, -rho], e)[500:] * np.sqrt(1 - rho * rho)


def test_long_run_factor_of_an_ar1_residual_is_its_spectrum_at_zero_over_white():
    # AR(1) residual, rho = 0.8: its spectrum is (1 + rho)/(1 - rho) = 9 times the white
    # level at frequency 0
    from identification.uncertainty import long_run_factor

    n, rho = 20_000, 0.8
    r = _ar1(rho, n, 3)
    assert long_run_factor(r) == pytest.approx(9.0, rel=0.25)


def test_inflated_covariance_is_the_plain_one_times_the_long_run_factor():
    from identification.identify import identify_full
    from identification.uncertainty import covariance

    true = ([1.0], [1.0, 0.6, 1.0], 0.5)
    exp = relay_experiment(*true, h=0.05, design="Rel2Ch2", noise_sigma=0.01, seed=4)
    ident = identify_full(exp, models=("sotd",), true_model=true, with_bode=False)
    fit, ex = ident.fits["sotd"], ident.experiment
    plain = covariance(fit, ex.t, ex.u, ex.y, ex.h, inflate=False)
    scalar = covariance(fit, ex.t, ex.u, ex.y, ex.h)
    assert scalar.inflation == plain.inflation > 0
    np.testing.assert_allclose(scalar.cov, plain.cov * plain.inflation, rtol=1e-12)


def test_critically_damped_sotd_is_detected_by_its_double_pole_only():
    from identification.uncertainty import critically_damped

    T = 7.3
    assert critically_damped("sotd", np.array([2 / T, 1 / T**2]))
    assert not critically_damped("sotd", np.array([2 / T * 1.001, 1 / T**2]))
    assert not critically_damped("soztd", np.array([2 / T, 1 / T**2]))
    assert not critically_damped("fotd", np.array([1 / T]))


def test_covariance_of_a_critically_damped_sotd_has_one_pole_parameter():
    # e^{-s}/(1 + 20 s)^2: the SOTD is the critically damped fit (a = (2p, p^2)); its
    # covariance lives on that curve (rank one in (a1, a0), sd(a0) = p sd(a1)) and is
    # narrower than the free pair's, which counts a parameter the fit did not estimate
    from identification.identify import identify_full
    from identification.uncertainty import covariance, jacobian

    true = ([1.0], [400.0, 40.0, 1.0], 1.0)
    exp = relay_experiment(*true, h=0.5, design="Rel2Ch2", noise_sigma=0.01, seed=0)
    ident = identify_full(exp, models=("fotd", "sotd"), true_model=true, with_bode=False)
    res = ident.result["models"]["sotd"]
    assert res["damping"]["critically_damped"]
    fit, ex = ident.fits["sotd"], ident.experiment
    u = covariance(fit, ex.t, ex.u, ex.y, ex.h, inflate=False)
    p = fit.a[0] / 2
    c = u.cov[:2, :2]
    assert c[0, 1] / np.sqrt(c[0, 0] * c[1, 1]) == pytest.approx(1.0, abs=1e-6)
    assert np.sqrt(c[1, 1] / c[0, 0]) == pytest.approx(p, rel=1e-6)
    _, _, J, r = jacobian(fit, ex.t, ex.u, ex.y, ex.h)
    free = np.linalg.inv(J.T @ J) * float(r @ r) / (J.shape[0] - J.shape[1])
    assert np.sqrt(c[0, 0]) < np.sqrt(free[0, 0])
    assert res["nugap"] <= res["uncertainty"]["nugap_bound"]
