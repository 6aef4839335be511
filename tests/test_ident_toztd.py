"""The fourth structure: the TOZTD (b1 s + b0)/(s^3 + a2 s^2 + a1 s + a0) e^{-Ls}
(``identification.models``, ``.fit``, ``.identify``): its exact discretisation, the nesting
on the SOZTD, the choice by the BIC, the real-pole alternative, its tunings and its
uncertainty."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from identification.fit import third_order_starts
from identification.identify import identify
from identification.models import KINDS, Model, simulate, zoh_batch, zoh_filters
from identification.structure import OSCILLATION_CYCLES, choose_best, unseen_oscillation
from identification.synthetic import relay_experiment
from identification.tuning import fotd_equivalent, tune


def _run(true, h, design, seed=0, sigma=0.01, models=KINDS):
    exp = relay_experiment(*true, h=h, design=design, noise_sigma=sigma, seed=seed)
    return identify(exp, models=models, true_model=true, with_bode=False)


@pytest.mark.parametrize("a,delay", [((3.0, 2.5, 0.7), 0.234), ((1.2, 0.5, 0.01), 0.3),
                                     ((5.0, 8.0, 4.0), 0.0)])
def test_the_batched_third_order_discretisation_is_the_exact_one(a, delay):
    a = np.array(a)
    nums, den, d = zoh_filters(a, delay, 0.1)
    nb, db, dd = zoh_batch(np.stack([a, a]), np.array([delay, delay]), 0.1)
    assert int(dd[0]) == d
    np.testing.assert_allclose(db[0], den, rtol=0, atol=1e-14)
    for i in range(3):
        np.testing.assert_allclose(nb[0, i], nums[i][1:], rtol=0, atol=1e-15)


def test_the_plain_float_third_order_path_is_the_batched_one():
    from identification.models import _zoh_scalar3

    rng = np.random.default_rng(1)
    for _ in range(50):
        a = np.abs(rng.standard_normal(3)) * 10 ** rng.uniform(-2, 2, 3)
        L, h = rng.uniform(0, 3), 10 ** rng.uniform(-2, 0)
        n1, d1, k1 = _zoh_scalar3(a[None], np.array([L]), h)
        nb, db, kb = zoh_batch(np.stack([a] * 3), np.full(3, L), h)  # three: numpy
        assert k1[0] == kb[0]
        np.testing.assert_allclose(d1[0], db[0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(n1[0], nb[0], rtol=1e-9, atol=1e-12 * np.abs(nb[0]).max())


def test_an_overflowing_search_step_costs_inf_without_a_warning():
    with warnings.catch_warnings(), np.errstate(over="warn", invalid="warn"):
        warnings.simplefilter("error")  # nothing may warn: the caller rejects inf
        # an unstable set over a long sample: e^{50 * 100} overflows
        _, den, _ = zoh_batch(np.array([[-50.0, 0.0, 0.0]] * 20), np.zeros(20), 100.0)
    assert not np.all(np.isfinite(den))


def test_third_order_starts_contain_the_second_order_model():
    den, L, h = np.array([1.0, 0.7, 0.1]), 1.3, 0.05
    a, d = third_order_starts(den, L, h)[0]
    # the first start is the second-order model with a pole 1e6 / h away
    p = 1.0 / (1e-6 * h)
    np.testing.assert_allclose(np.polymul(den, [1.0, p])[1:], a, rtol=1e-12)
    assert d == pytest.approx(L - 1e-6 * h)
    u = np.r_[np.zeros(20), np.ones(400)]
    y2 = simulate(Model((1.0,), tuple(den), L), u, h)
    y3 = simulate(Model((p,), (1.0, *a), d), u, h)
    assert np.max(np.abs(y3 - y2)) < 1e-6


def test_a_third_order_process_is_fitted_and_chosen_as_the_toztd():
    # three distinct lags and a delay: beyond the paper's three structures
    den = np.polymul(np.polymul([2.0, 1.0], [0.7, 1.0]), [0.3, 1.0])
    true = ([1.0], list(den), 0.4)
    res = _run(true, 0.02, "Rel2Ch2")
    m = res["models"]
    assert res["best"] == "toztd", res["best_reason"]
    assert res["best_reason"].startswith("toztd")
    assert m["toztd"]["nugap"] < 0.02
    assert m["toztd"]["nugap"] < m["soztd"]["nugap"] and m["toztd"]["nugap"] < m["sotd"]["nugap"]
    assert res["nesting"]["checks"]["toztd<=soztd"] is True
    # the process has no zero, and the zero does not earn its parameter: the reported
    # TOZTD is the zero-free third-order model, its covariance without b1
    form = m["toztd"]["form"]
    assert form["zero"] is False and "no zero" in form["reason"]
    assert len(m["toztd"]["num"]) == 1
    p = m["toztd"]["uncertainty"]["param_std"]
    assert set(p) >= {"a2", "a1", "a0", "L", "b0"} and "b1" not in p
    assert all(np.isfinite(v) and v >= 0 for v in p.values())
    assert res["tuning"]["model"] == "toztd"
    assert res["tuning"]["pi"]["K"] > 0 and res["tuning"]["pi"]["Ti"] > 0


def test_a_zero_that_earns_its_parameter_is_kept():
    # an inverse response: (1 - 0.5 s)/((1 + 2 s)(1 + 0.7 s)(1 + 0.3 s)) e^{-0.4 s}
    den = np.polymul(np.polymul([2.0, 1.0], [0.7, 1.0]), [0.3, 1.0])
    res = _run(([-0.5, 1.0], list(den), 0.4), 0.02, "Rel2Ch2")
    m = res["models"]["toztd"]
    assert res["best"] == "toztd"
    assert m["form"]["zero"] is True and m["form"]["bic_gain_of_the_zero"] > 2
    assert len(m["num"]) == 2 and "b1" in m["uncertainty"]["param_std"]
    assert m["num"][0] / m["num"][1] == pytest.approx(-0.5, abs=0.05)  # Tz
    assert m["nugap"] < 0.01 < res["models"]["soztd"]["nugap"]
    assert res["nesting"]["checks"]["toztd<=soztd"] is True


def test_a_first_order_process_does_not_choose_the_toztd():
    res = _run(([1.0], [0.5, 1.0], 0.2), 0.01, "Rel2Ch0")
    assert res["best"] == "fotd"
    assert "toztd +" in res["best_reason"]  # reported, and behind by its BIC
    assert res["nesting"]["ok"]


def test_an_oscillation_the_record_cannot_show_gives_a_real_pole_toztd():
    # a chain of four lags 1/((1 + s)(1 + 0.5 s)(1 + 0.25 s)(1 + 0.125 s)) (P5, alpha 0.5),
    # two relay switches: the free third-order fit takes a complex pair it cannot see a
    # period of; the reported TOZTD is three real lags, and it is the better model
    den = np.polymul(np.polymul([1.0, 1.0], [0.5, 1.0]), np.polymul([0.25, 1.0], [0.125, 1.0]))
    res = _run(([1.0], list(den), 0.0), 0.05, "Rel2Ch0")
    m = res["models"]["toztd"]
    note = m["form"]
    assert note["real_poles"] is True and "three real lags" in note["reason"]
    assert "spans only" in note["reason"]
    poles = np.roots(m["den"])
    assert np.all(np.abs(poles.imag) <= 1e-6 * np.abs(poles).max()) and np.all(poles.real < 0)
    assert note["free_mse"] <= m["mse"] * (1 + 1e-9)  # the free fit is the lower MSE
    assert res["best"] == "toztd"
    assert m["nugap"] < 0.5 * res["models"]["sotd"]["nugap"]


def test_a_toztd_that_cannot_win_is_not_refitted_with_real_lags():
    # e^{-0.5 s}/(1 + s)^2, Rel2Ch2: the SOTD is the process; the free third-order fit's
    # complex pair is unseen, but no form of it can beat the SOTD's BIC: it is left as
    # fitted (and not chosen), no real-lag fits are run for it
    res = _run(([1.0], [1.0, 2.0, 1.0], 0.5), 0.05, "Rel2Ch2")
    note = res["models"]["toztd"]["form"]
    assert res["best"] == "sotd"
    assert note["examined"] is False and note["real_poles"] is False
    assert "left as fitted" in note["reason"] and "spans only" in note["reason"]
    poles = np.roots(res["models"]["toztd"]["den"])
    assert np.any(np.abs(poles.imag) > 1e-6 * np.abs(poles))  # the free pair kept


def test_unseen_oscillation_counts_the_damped_periods_of_the_record():
    class _F:
        def __init__(self, den):
            self.model = Model((1.0,), tuple(den), 0.0)

    class _Ex:
        def __init__(self, T):
            self.t = np.linspace(0.0, T, 101)
            self.u = np.r_[0.0, np.ones(100)]
            self.h = T / 100

    den = np.polymul([1.0, 2.0], [1.0, 0.2, 1.0])  # w_d = sqrt(0.99): a period of 6.3 s
    period = 2 * np.pi / np.sqrt(0.99)
    assert unseen_oscillation(_F(den), _Ex(0.5 * period)) is not None
    assert unseen_oscillation(_F(den), _Ex(1.2 * period * OSCILLATION_CYCLES)) is None
    assert unseen_oscillation(_F(np.poly([-1.0, -2.0, -3.0])), _Ex(1.0)) is None


def test_a_refused_kind_is_not_chosen_whatever_its_bic():
    class _Fit:
        def __init__(self, mse):
            self.mse = mse

    fits = {"fotd": _Fit(1e-2), "sotd": _Fit(1e-3), "toztd": _Fit(1e-6)}
    assert choose_best(fits, n_eff=500)[0] == "toztd"
    best, reason = choose_best(fits, n_eff=500, refused={"toztd": "a reason"})
    assert best == "sotd" and "toztd is not eligible: a reason" in reason


def test_a_near_integrating_toztd_is_tuned_without_overflow():
    # the slow pole 1e-225: an integrator to any record
    m = Model((0.028, 0.0216), (1.0, 0.854, 0.182, 1.7e-225), 0.82, "toztd")
    fo = fotd_equivalent(m)
    # K_v = b0/a1; the lags and the zero as delay: L + a2/a1 - b1/b0
    assert fo["Kv"] == pytest.approx(0.0216 / 0.182)
    assert fo["L"] == pytest.approx(0.82 + 0.854 / 0.182 - 0.028 / 0.0216)
    t = tune(m, with_migo=True)
    assert np.isfinite(t["amigo_pi"]["K"])


def test_only_the_paper_three_asked_for_gives_no_toztd():
    res = _run(([1.0], [0.5, 1.0], 0.2), 0.01, "Rel2Ch0", models=("fotd", "sotd", "soztd"))
    assert set(res["models"]) == {"fotd", "sotd", "soztd"}
    assert "toztd" not in res["best_reason"]


def test_the_toztd_alone_is_fitted_from_an_internal_sotd():
    den = np.polymul(np.polymul([2.0, 1.0], [0.7, 1.0]), [0.3, 1.0])
    res = _run(([1.0], list(den), 0.4), 0.02, "Rel2Ch2", models=("toztd",))
    assert set(res["models"]) == {"toztd"} and res["best"] == "toztd"
    assert res["models"]["toztd"]["nugap"] < 0.05


def test_a_toztd_lag_beyond_the_record_is_not_eligible():
    # a real-time faceplate run of the double tank that missed 0.9 % of its scans
    # (tests/data/realtime_missed_samples.*): the real-lag TOZTD has T1 = 758 s on a 133 s
    # record, a negative static gain and the lowest BIC; it must not be chosen
    import csv
    import json
    from pathlib import Path

    base = Path(__file__).with_name("data") / "realtime_missed_samples"
    with open(f"{base}.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    exp = {k: np.array([float(r[k]) for r in rows]) for k in ("t", "u", "y")}
    exp["phase"] = np.array([r["phase"] for r in rows])
    exp["meta"] = json.loads(Path(f"{base}.meta.json").read_text())
    res = identify(exp, with_bode=False)
    form = res["models"]["toztd"]["form"]
    assert "slowest lag" in form["refused"] and "not eligible" in res["best_reason"]
    assert res["best"] != "toztd"
    best = res["models"][res["best"]]
    assert best["num"][-1] / best["den"][-1] > 0  # the direct-acting tank's positive gain


def test_a_toztd_of_the_other_sign_than_the_sotd_is_not_eligible():
    from identification.experiment import Experiment
    from identification.fit import FitResult
    from identification.structure import third_order_form

    t = np.arange(0.0, 50.0, 0.1)
    ex = Experiment(t, np.r_[np.zeros(10), np.ones(t.size - 10)], np.zeros(t.size))

    def fit(num, den, kind):
        return FitResult(Model(num, den, 0.1, kind), 1e-4, 90.0, np.zeros(t.size), 0.0, 0.0,
                         1, a=np.asarray(den[1:], dtype=float), L=0.1)

    fits = {"sotd": fit((1.0,), (1.0, 2.0, 1.0), "sotd"),
            "toztd": fit((-1.0,), (1.0, 3.0, 3.0, 1.0), "totd")}  # zero-free, real lags
    note = third_order_form(fits, ex, 0.1, n_eff=400.0)
    assert "other sign" in note["refused"] and "not eligible" in note["reason"]
    fits["toztd"] = fit((1.0,), (1.0, 3.0, 3.0, 1.0), "totd")
    assert "refused" not in third_order_form(fits, ex, 0.1, n_eff=400.0)


def test_an_unstable_toztd_pair_is_replaced_by_real_lags():
    # the bounds a >= 0 keep an FOTD or SOTD stable, not a third order: a free TOZTD with
    # a2 a1 < a0 (an unstable complex pair, as the double-tank demo's zeta = -0.115) is
    # refitted with three real lags whether or not it could win the choice
    from identification.experiment import uniform
    from identification.fit import FitResult
    from identification.identify import identify_full
    from identification.structure import stable_poles, third_order_form

    exp = relay_experiment([1.0], [1.0, 2.0, 1.0], 0.5, h=0.05, design="Rel2Ch2",
                           noise_sigma=0.01, seed=0)
    full = identify_full(exp, with_bode=False)
    ex, _ = uniform(full.experiment)
    fits = {k: f for k, f in full.fits.items() if k != "toztd"}
    sotd = fits["sotd"]
    den = (1.0, 0.1, 1.0, 1.0)  # s^3 + 0.1 s^2 + s + 1: 0.1 * 1 < 1
    bad = Model(sotd.model.num, den, sotd.model.delay, "totd")
    assert not stable_poles(bad)
    fits["toztd"] = FitResult(bad, sotd.mse * 1.5, 0.0, sotd.yhat, sotd.offset, 0.0, 1,
                              a=np.asarray(den[1:]), L=sotd.model.delay)
    note = third_order_form(fits, ex, ex.h, n_eff=float(ex.y.size))
    assert "unstable" in note["reason"] and note["real_poles"] is True
    poles = np.roots(fits["toztd"].model.den)
    assert stable_poles(fits["toztd"].model)
    assert np.all(np.abs(poles.imag) <= 1e-6 * np.abs(poles).max())
