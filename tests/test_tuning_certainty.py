"""The tuning's certainty over the model's uncertainty set (identification.tuning_certainty)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from identification import tuning_certainty as tc
from identification.identify import identify_full
from identification.models import Model
from identification.synthetic import relay_experiment
from identification.tuning import amigo, fotd_equivalent, sensitivity_peak
from identification.uncertainty import Uncertainty, covariance, sampled_nugap

FOTD = Model((1.0,), (1.0, 1.0), 1.0, "fotd")  # e^{-s}/(1 + s)
INTEGRATOR = Model((1.0,), (1.0, 0.0), 1.0, "fotd")  # e^{-s}/s
LAG3 = Model((0.5, 1.0), (1.0, 3.0, 3.0, 1.0), 0.2, "toztd")  # (1 + s/2) e^{-0.2 s}/(1 + s)^3


def _nominal_figures(m: Model, K: float, Ti: float, Td: float = 0.0) -> tc.LoopFigures:
    w = tc.frequency_grid(m)
    return tc.loop_figures(tc.model_set(m, None).response(w), w, K, Ti, Td)


@pytest.mark.parametrize("m", [FOTD, INTEGRATOR, LAG3])
def test_nominal_ms_is_the_tunings_ms(m):
    pi = amigo(fotd_equivalent(m))["pi"]
    fig = _nominal_figures(m, pi["K"], pi["Ti"])
    assert fig.stable[0]
    assert fig.ms[0] == pytest.approx(sensitivity_peak(m, pi["K"], pi["Ti"]), rel=1e-9)
    assert 1.0 < fig.gm[0] < math.inf and 0.0 < fig.pm_deg[0] < 90.0


def test_margins_of_a_proportional_loop_match_the_ultimate_point():
    ku, wu = FOTD.ultimate()
    half = _nominal_figures(FOTD, 0.5 * ku, math.inf)
    assert half.gm[0] == pytest.approx(2.0, rel=1e-3)
    # P control K on e^{-s}/(1 + s): |L| = 1 at w = sqrt(K^2 - 1), pm = 180 - atan w - w
    w1 = math.sqrt((0.5 * ku) ** 2 - 1.0)
    assert half.pm_deg[0] == pytest.approx(180 - math.degrees(math.atan(w1) + w1), abs=0.2)


@pytest.mark.parametrize("gain", [0.95, 1.05])
def test_stability_flips_at_the_ultimate_gain(gain):
    ku, _ = FOTD.ultimate()
    fig = _nominal_figures(FOTD, gain * ku, 1e9)
    assert bool(fig.stable[0]) is (gain < 1)
    assert math.isinf(fig.ms[0]) is (gain > 1)


def test_an_integrating_loop_driven_unstable_by_its_integral_gain():
    # e^{-s}/s with PI: too short an integral time leaves a phase lag beyond 180 deg at
    # the grid's lowest frequencies (the branch starts above the ray left of -1)
    stable = _nominal_figures(INTEGRATOR, 0.3, 15.0)
    unstable = _nominal_figures(INTEGRATOR, 0.3, 0.5)
    assert stable.stable[0] and not unstable.stable[0]


def test_load_iae_matches_a_time_domain_simulation():
    from identification.truth import load_iae
    from plant_sim.lti import LTIProcess

    for m in (FOTD, INTEGRATOR, LAG3):
        pi = amigo(fotd_equivalent(m))["pi"]
        _, wu = m.ultimate()
        tu = 2 * math.pi / wu
        horizon = max(40 * tu, 10 * pi["Ti"])
        fft = tc.load_iae(tc.model_set(m, None), pi["K"], pi["Ti"], horizon=horizon)[0]
        sim = load_iae(LTIProcess(m.num, m.den, m.delay, h=tu / 400), pi, horizon)
        assert fft == pytest.approx(sim, rel=5e-3)


def test_harmonic_delays_are_the_exponentials_on_the_harmonic_grid():
    L = np.array([0.0, 1.0, 37.5, 1234.5])
    dw = 2 * math.pi / 5000.0
    k = np.arange(2049)
    want = np.exp(-1j * (dw * k)[None, :] * L[:, None])
    assert np.max(np.abs(tc.harmonic_delays(L, dw, k.size) - want)) < 1e-11
    mset = tc.model_set(LAG3, None)
    assert np.allclose(mset.response(dw * k[1:], tc.harmonic_delays(mset.L, dw, 2049)[:, 1:]),
                       mset.response(dw * k[1:]), rtol=1e-11, atol=0.0)


def _fitted(sigma=0.01, seed=0):
    true = ([1.0], [400.0, 40.0, 1.0], 1.0)  # e^{-s}/(1 + 20 s)^2
    exp = relay_experiment(*true, h=0.5, design="Rel2Ch0", noise_sigma=sigma, seed=seed)
    idn = identify_full(exp, true_model=true, with_bode=False)
    best = idn.result["best"]
    fit = idn.fits[best]
    ex = idn.experiment
    return idn, fit, covariance(fit, ex.t, ex.u, ex.y, ex.h)


def test_the_set_is_the_nugap_bounds_samples():
    _, fit, unc = _fitted()
    mset = tc.model_set(fit.model, unc)
    assert mset.size + mset.excluded == 65  # the nominal and the 64 samples
    w = tc.frequency_grid(fit.model)
    P = mset.response(w)
    assert np.allclose(P[0], fit.model.freqresp(w))
    # the same draws as the bound's: the bound is the 95 % quantile of their distances
    from identification.metrics import chordal

    sup = np.max(chordal(P[1:], np.broadcast_to(P[0], P[1:].shape)), axis=1)
    q = sampled_nugap(fit.model.kind, unc, fit.model)
    assert np.quantile(sup, 0.95) == pytest.approx(q, rel=0.05)


def test_assess_reports_the_engineers_figures_and_a_certain_answer():
    idn, fit, unc = _fitted()
    tuning = idn.result["tuning"]
    out = tc.tuning_certainty(fit.model, unc, tuning["pi"], tuning["pid"])
    assert set(out) >= {"worst_ms", "ms_p50", "gm_min", "pm_min", "certain", "threshold_ms",
                        "reason"}
    assert out["threshold_ms"] == tc.THRESHOLD_MS
    assert out["worst_ms"] >= out["ms_p50"] >= 1.0
    assert out["worst_ms"] >= out["nominal_ms"] == pytest.approx(tuning["pi"]["Ms"], rel=1e-6)
    assert out["certain"] is (out["worst_ms"] <= out["threshold_ms"])
    assert out["certain"] and "keeps M_s" in out["reason"] and "robust_pi" not in out
    assert out["gm_min"] > 1.0 and out["pm_min"] > 0.0
    assert out["pid"]["worst_ms"] >= 1.0
    assert out["iae_load"]["max"] >= out["iae_load"]["nominal"] > 0


def test_a_wider_set_is_never_less_pessimistic():
    idn, fit, unc = _fitted(sigma=0.05)
    pi = idn.result["tuning"]["pi"]
    worst = [tc.tuning_certainty(fit.model, unc, pi, scale=s)["worst_ms"]
             for s in (1.0, 2.0, 4.0)]
    assert worst[0] <= worst[1] <= worst[2]


def test_not_certain_offers_a_robust_pi_that_holds_the_threshold_on_the_set():
    idn, fit, unc = _fitted(sigma=0.05)
    pi = dict(idn.result["tuning"]["pi"])
    pi["K"] *= 2.5  # an aggressive PI: beyond M_s 2 on part of the set
    out = tc.tuning_certainty(fit.model, unc, pi, threshold_ms=1.6, scale=2.0)
    assert not out["certain"]
    assert out["worst_ms"] is None or out["worst_ms"] > 1.6
    rob = out["robust_pi"]
    assert rob["worst_ms"] <= 1.6 * (1 + 1e-6)
    assert "robust PI" in out["reason"]
    again = tc.tuning_certainty(fit.model, unc, rob, threshold_ms=1.6, scale=2.0)
    assert again["certain"]


def test_without_a_covariance_the_set_is_the_nominal_alone():
    out = tc.tuning_certainty(FOTD, None, amigo(fotd_equivalent(FOTD))["pi"])
    assert out["models"] == 1 and out["worst_ms"] == pytest.approx(out["ms_p50"])


def test_a_malformed_pi_is_not_certain_and_says_why():
    unc = Uncertainty(["a0", "L", "b0"], np.array([1.0, 1.0, 1.0]), np.eye(3) * 1e-6, 1.0, 100)
    for pi in (None, {"K": math.nan, "Ti": 1.0}, {"Ti": 1.0}):
        out = tc.tuning_certainty(FOTD, unc, pi)
        assert out["certain"] is False and out["worst_ms"] is None
        assert "no usable PI" in out["reason"]


def test_set_scale_table_lookup():
    table = dict(tc.SET_SCALE)
    try:
        tc.SET_SCALE.clear()
        tc.SET_SCALE.update({1: 3.0, 2: 2.0, 4: 1.5})
        assert tc.set_scale(1) == 3.0 and tc.set_scale(3) == 2.0 and tc.set_scale(9) == 1.5
        assert tc.set_scale(0) == tc.set_scale(None) == tc.SET_SCALE_DEFAULT
    finally:
        tc.SET_SCALE.clear()
        tc.SET_SCALE.update(table)


def test_every_result_carries_the_tunings_certainty_with_the_jobs_threshold():
    from identification.errors import JobError
    from identification.worker import run_job

    true = ([1.0], [400.0, 40.0, 1.0], 1.0)
    exp = relay_experiment(*true, h=0.5, design="Rel2Ch0", noise_sigma=0.01, seed=0)
    payload = {"experiment": exp, "models": ["fotd", "sotd"]}
    res = run_job(payload)
    tun = res["certainty"]["tuning"]
    assert tun["threshold_ms"] == tc.THRESHOLD_MS and tun["certain"] is True
    assert tun["set_scale"] == tc.set_scale(len(exp["meta"]["switch_times"]))
    strict = run_job({**payload, "threshold_ms": 1.05})["certainty"]["tuning"]
    assert strict["threshold_ms"] == 1.05 and strict["certain"] is False
    assert strict["robust_pi"]["worst_ms"] <= 1.05 * (1 + 1e-6)
    for bad in (0.9, "2", math.nan, True):
        with pytest.raises(JobError, match="threshold_ms"):
            run_job({**payload, "threshold_ms": bad})
