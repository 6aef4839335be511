"""Model choice: which model the evidence supports, and the offset it is fitted
with (``identification.identify``: ``prefer_overdamped``, ``choose_best``,
``offset_rule``)."""

from __future__ import annotations

import numpy as np
import pytest

from identification.experiment import Experiment
from identification.identify import identify
from identification.nuisance import colour_limit, offset_rule
from identification.structure import (
    BIC_TIE,
    NESTING_RTOL,
    OSCILLATION_CYCLES,
    choose_best,
    excited_duration,
    oscillation_cycles,
)
from identification.synthetic import relay_experiment


class _Fit:
    def __init__(self, mse: float, fixed_offset: float | None = None):
        self.mse = mse
        self.fixed_offset = fixed_offset


def test_oscillation_cycles_counts_damped_periods_and_none_for_real_poles():
    # s^2 + 2 zeta wn s + wn^2 with wn = 1, zeta = 0.6: w_d = 0.8, period 2 pi / 0.8
    a = np.array([1.2, 1.0])
    assert oscillation_cycles(a, 2 * np.pi / 0.8) == pytest.approx(1.0)
    assert oscillation_cycles(a, 3 * 2 * np.pi / 0.8) == pytest.approx(3.0)
    assert oscillation_cycles(np.array([2.0, 1.0]), 1e6) == 0.0  # double real pole
    assert oscillation_cycles(np.array([3.0, 1.0]), 1e6) == 0.0  # two real poles


def test_excited_duration_starts_at_the_first_move_of_u():
    t = np.arange(100) * 0.1
    u = np.zeros(100)
    u[30:] = 1.0
    ex = Experiment(t=t, u=u, y=np.zeros(100))
    assert excited_duration(ex) == pytest.approx(t[-1] - t[29])


def test_the_soztd_zero_must_earn_its_parameter_against_the_free_pole_sotd():
    # the reported SOTD is the critically damped one (MSE 1.2); the free-pole SOTD had
    # 1.0 and the SOZTD (free poles and a zero) 0.999: the zero buys nothing
    fits = {"fotd": _Fit(2.0), "sotd": _Fit(1.2), "soztd": _Fit(0.999)}
    assert choose_best(fits, n_eff=500)[0] == "soztd"  # against the double pole only
    kind, reason = choose_best(fits, n_eff=500, free_sotd_mse=1.0)
    assert kind == "sotd"
    assert "zero" in reason and "free-pole sotd" in reason
    # a zero that pays for itself is still chosen
    assert choose_best({"fotd": _Fit(2.0), "sotd": _Fit(1.2), "soztd": _Fit(0.9)},
                       n_eff=500, free_sotd_mse=1.0)[0] == "soztd"


def test_the_critically_damped_sotd_counts_as_many_parameters_as_the_fotd():
    # process 22 (e^-s / (1 + 0.01 s)^2), Rel2Ch2 seed 1: the double-pole SOTD fits 0.65 %
    # better than the FOTD with the same three parameters K, T, L
    fits = {"fotd": _Fit(8.379e-5), "sotd": _Fit(8.324e-5)}
    kind, reason = choose_best(fits, n_eff=448, free_sotd_mse=8.292e-5)
    assert kind == "sotd"
    assert "fotd +3.0" in reason  # 448 ln(8.379 / 8.324) = 2.95, no parameter more
    # the free-pole SOTD (four parameters) with that MSE would not earn its parameter
    assert choose_best(fits, n_eff=448)[0] == "fotd"
    # with as many parameters as the FOTD it needs no margin: a lower BIC by 0.4 is enough
    # (process 22, seed 0), a higher one by 0.2 is not (seed 2)
    near = {"fotd": _Fit(9.9965e-5), "sotd": _Fit(9.9886e-5)}
    assert choose_best(near, n_eff=468, free_sotd_mse=9.98e-5)[0] == "sotd"
    near = {"fotd": _Fit(1.02608e-4), "sotd": _Fit(1.02647e-4)}
    assert choose_best(near, n_eff=471, free_sotd_mse=1.0255e-4)[0] == "fotd"
    # a richer model still needs more than BIC_TIE
    rich = {"fotd": _Fit(9.9965e-5), "soztd": _Fit(9.9886e-5 * 0.99)}
    assert choose_best(rich, n_eff=468)[0] == "fotd"


def test_offset_rule_fixes_the_offset_only_for_a_coloured_residual_with_a_noise_phase():
    fits = {"fotd": _Fit(1.0), "sotd": _Fit(0.5)}
    fixed, reason = offset_rule(fits, 0.25, 3.0)
    assert fixed and "coloured" in reason and "0.25" in reason
    fixed, reason = offset_rule(fits, 0.25, 1.0)
    assert not fixed and "white" in reason
    fixed, reason = offset_rule(fits, None, 3.0)
    assert not fixed and "noise phase" in reason
    fixed, _ = offset_rule({"sotd": _Fit(0.5, fixed_offset=0.25)}, 0.25, 3.0)
    assert not fixed  # already fixed


def test_a_long_run_factor_within_its_sampling_error_of_1_counts_as_white():
    # process 21 (Rel2Ch2, seed 2) had f = 1.013 on 12,578 samples: one standard error of
    # the Bartlett estimate there is sqrt(16/3) N^(-1/4) = 0.218, so f is white
    fits = {"fotd": _Fit(1.0), "sotd": _Fit(0.5)}
    lim = colour_limit(12578)
    assert lim == pytest.approx(1.0 + np.sqrt(16.0 / 3.0) * 12578 ** -0.25)
    assert colour_limit(450) > lim > 1.0  # a shorter record: a wider sampling error
    fixed, reason = offset_rule(fits, 0.25, 1.013, 12578)
    assert not fixed and "white" in reason and f"{lim:.2f}" in reason
    fixed, reason = offset_rule(fits, 0.25, lim + 0.01, 12578)
    assert fixed and "coloured" in reason
    # without the record length any factor above 1 counts (the rule before)
    assert offset_rule(fits, 0.25, 1.013)[0]


def _run(true, h, design, seed=0, sigma=0.01):
    exp = relay_experiment(*true, h=h, design=design, noise_sigma=sigma, seed=seed)
    return identify(exp, true_model=true, with_bode=False)


def test_a_high_order_lag_on_a_short_record_gets_real_poles_and_the_measured_offset():
    # 1/(1 + s)^4 without delay, two relay switches: an SOTD does not explain it (coloured
    # residual), and a complex pair fitted to it would claim an oscillation shorter records
    # cannot show
    true = ([1.0], [1.0, 4.0, 6.0, 4.0, 1.0], 0.0)
    res = _run(true, 0.02, "Rel2Ch0")
    nu = res["nuisance"]
    assert nu["offset_fixed"] is True and "coloured" in nu["offset_reason"]
    for m in res["models"].values():
        assert m["offset"] == pytest.approx(nu["operating_point"])
    s = res["models"]["sotd"]
    _, a1, a0 = s["den"]
    assert a1 * a1 == pytest.approx(4 * a0, rel=1e-9)  # the double real pole
    dmp = s["damping"]
    assert dmp["free_zeta"] < 1 and dmp["critically_damped"] is True
    # the data prefer the complex pair by BIC, but it would swing back only beyond the record
    assert dmp["bic_gain_of_the_complex_pair"] > BIC_TIE
    assert dmp["oscillation_cycles"] < OSCILLATION_CYCLES
    assert "cannot show" in dmp["reason"]
    f = {k: m["fit_optimum"]["mse"] for k, m in res["models"].items()}
    assert f["sotd"] <= f["fotd"] * (1 + NESTING_RTOL)
    assert f["soztd"] <= f["sotd"] * (1 + NESTING_RTOL)
    assert res["nesting"]["ok"]
    assert res["best_reason"].startswith(res["best"])
    assert res["models"][res["best"]]["nugap"] < 0.08


def test_an_exact_structure_keeps_its_estimated_offset():
    # e^{-0.2 s}/(1 + 0.5 s): the FOTD explains the record, its residual is white
    res = _run(([1.0], [0.5, 1.0], 0.2), 0.01, "Rel2Ch0")
    assert res["nuisance"]["offset_fixed"] is False
    assert res["best"] == "fotd"
    assert res["models"]["fotd"]["nugap"] < 0.02


def test_a_resonance_seen_over_several_periods_keeps_its_complex_pair():
    # e^{-0.5 s}/(s^2 + 0.6 s + 1): zeta 0.3; the chirp record spans several of its periods
    res = _run(([1.0], [1.0, 0.6, 1.0], 0.5), 0.05, "Rel2Ch2")
    dmp = res["models"]["sotd"]["damping"]
    assert dmp["critically_damped"] is False
    assert dmp["oscillation_cycles"] >= OSCILLATION_CYCLES
    assert "periods" in dmp["reason"]


def test_a_critically_damped_fit_that_ran_off_to_infinity_keeps_the_free_pair(monkeypatch):
    import dataclasses
    import sys

    ident = sys.modules["identification.structure"]

    def runaway(fit, ex, h):  # T -> infinity: a = (2/T, 1/T^2) = (0, 0)
        return dataclasses.replace(fit, a=np.zeros(2))

    monkeypatch.setattr(ident, "overdamped_sotd", runaway)
    true = ([1.0], [1.0, 4.0, 6.0, 4.0, 1.0], 0.0)
    res = _run(true, 0.02, "Rel2Ch0")
    dmp = res["models"]["sotd"]["damping"]
    assert dmp["critically_damped"] is False and "ran off" in dmp["reason"]
    assert dmp["bic_gain_of_the_complex_pair"] != dmp["bic_gain_of_the_complex_pair"]  # nan
    _, a1, a0 = res["models"]["sotd"]["den"]
    assert a0 > 0 and a1 > 0
