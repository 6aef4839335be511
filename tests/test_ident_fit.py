"""The fit pipeline on noise-free data: parameters within 1 %, bounds, non-stationary start."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete, dlsim, tf2ss

from identification.errors import LogError
from identification.identify import identify
from identification.spline import gcv_lambda
from identification.structure import choose_best
from identification.synthetic import relay_experiment

SOTD = ([0.1], [1.0, 0.7, 0.1], 1.5)  # 1/((1+2s)(1+5s)) e^{-1.5s}
SOZTD = ([0.3, 0.1], [1.0, 0.7, 0.1], 0.8)  # (1+3s)/((1+2s)(1+5s)) e^{-0.8s}


def _close(model, num, den, delay, rel=0.01):
    got = np.concatenate((model["num"][-len(num):], model["den"][1:], [model["delay"]]))
    want = np.concatenate((num, den[1:], [delay]))
    np.testing.assert_allclose(got, want, rtol=rel, atol=0)


@pytest.mark.parametrize(("kind", "true"), [("sotd", SOTD), ("soztd", SOZTD)])
def test_noise_free_parameters_within_one_percent(kind, true):
    exp = relay_experiment(*true, h=0.05, design="Rel2Ch2")
    res = identify(exp, models=(kind,), true_model=true, with_bode=False)
    _close(res["models"][kind], *true)
    assert res["models"][kind]["nugap"] < 1e-3
    assert res["models"][kind]["fit_percent"] > 99.9


def test_integrating_process_is_found_on_the_a0_bound():
    true = ([0.5], [1.0, 0.5, 0.0], 1.0)  # 0.5/(s(s+0.5)) e^{-s}
    exp = relay_experiment(*true, h=0.05, design="Rel2Ch0")
    res = identify(exp, models=("sotd",), true_model=true, with_bode=False)
    m = res["models"]["sotd"]
    assert m["den"][2] == pytest.approx(0.0, abs=1e-4)
    assert m["num"][0] == pytest.approx(0.5, rel=0.01)
    assert m["delay"] == pytest.approx(1.0, rel=0.01)
    assert m["tunings"]["fotd_equivalent"]["method"].startswith("integrating")


def test_non_stationary_start_offset_and_drift_are_estimated():
    num, den, L, h = *SOTD, 0.05
    n, d = 1200, int(round(SOTD[2] / 0.05))
    t = h * np.arange(n)
    u = np.where((t // 8) % 2 == 0, 1.0, -1.0)
    u[:40] = 0.0
    sysd = cont2discrete(tf2ss(num, den), h, method="zoh")
    x0 = np.array([0.8, -0.6])  # away from the steady state of u = 0
    _, y, _ = dlsim(sysd[:4] + (h,), np.concatenate((np.zeros(d), u[:-d])), x0=x0)
    y = y[:, 0] + 3.0 + 0.002 * t
    res = identify({"t": t, "u": u, "y": y}, models=("sotd",), with_bode=False)
    m = res["models"]["sotd"]
    _close(m, num, den, L)
    assert m["drift"] == pytest.approx(0.002, rel=0.01)
    assert m["offset"] == pytest.approx(3.0, abs=0.01)


def test_all_models_pipeline_and_best_choice():
    exp = relay_experiment(*SOTD, h=0.1, design="Rel2Ch2")
    res = identify(exp, true_model=SOTD)
    assert set(res["models"]) == {"fotd", "sotd", "soztd", "toztd"}
    assert res["best"] == "sotd"
    assert res["tuning"]["model"] == "sotd"
    assert {"K", "Ti", "Ms"} <= set(res["tuning"]["pi"])
    assert {"K", "Ti", "Td", "Ms"} <= set(res["tuning"]["pid"])
    ex = res["experiment"]
    assert ex["samples"] == len(exp["t"]) and ex["h"] == pytest.approx(0.1)
    assert ex["duration"] == pytest.approx(exp["t"][-1])
    for kind, m in res["models"].items():
        assert m["delay"] >= 0 and all(c >= 0 for c in m["den"]), kind
        assert 0 <= m["nugap"] <= m["vinnicombe"] <= 1
        assert len(m["den"]) == {"fotd": 2, "toztd": 4}.get(kind, 3)
        assert len(m["bode"]["w"]) == len(m["bode"]["mag"])
    # the FOTD cannot fit a second-order process exactly
    assert res["models"]["fotd"]["mse"] > 100 * res["models"]["sotd"]["mse"]


def test_choose_best_rule():
    """Lowest BIC on the effective sample size; a richer model must gain more than the tie
    margin, and the reason names the choice."""

    class F:
        def __init__(self, mse):
            self.mse = mse

    # equal fits: the simplest model
    kind, reason = choose_best({"fotd": F(1.0), "sotd": F(1.0), "soztd": F(1.0)}, n_eff=500)
    assert kind == "fotd" and reason.startswith("fotd: lowest BIC")
    # the SOTD clearly better, the SOZTD's zero buys a fraction of a per cent: SOTD
    assert choose_best({"fotd": F(2.0), "sotd": F(1.0), "soztd": F(0.999)}, n_eff=500)[0] \
        == "sotd"
    # the SOZTD clearly better
    assert choose_best({"fotd": F(2.0), "sotd": F(1.0), "soztd": F(0.9)}, n_eff=500)[0] \
        == "soztd"
    # fewer independent samples: the same gain no longer pays for the parameter
    assert choose_best({"fotd": F(1.05), "sotd": F(1.0)}, n_eff=2000)[0] == "sotd"
    assert choose_best({"fotd": F(1.05), "sotd": F(1.0)}, n_eff=50)[0] == "fotd"


def test_gcv_picks_more_smoothing_for_noisier_data():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 1, 2000)
    clean = np.sin(6 * x)
    lam_lo = gcv_lambda(clean + 0.001 * rng.standard_normal(x.size))
    lam_hi = gcv_lambda(clean + 0.05 * rng.standard_normal(x.size))
    assert lam_hi > 100 * lam_lo


def test_bad_experiment_dict_raises_log_error():
    with pytest.raises(LogError, match="no excitation"):
        identify({"t": np.arange(50.0), "u": np.ones(50), "y": np.arange(50.0)})
    with pytest.raises(ValueError, match="unknown model kinds"):
        identify(relay_experiment(*SOTD, h=0.1, design="Rel2Ch0"), models=("pid",))


def test_choose_best_treats_rounding_level_mse_as_equal():
    class F:
        def __init__(self, mse):
            self.mse = mse

    fits = {"fotd": F(1e-3), "sotd": F(3e-30), "soztd": F(1e-31)}
    assert choose_best(fits)[0] == "soztd"
    assert choose_best(fits, floor=1e-20)[0] == "sotd"


def test_u_moving_only_at_the_end_is_a_log_error_not_a_crash():
    n = 60
    u = np.zeros(n)
    u[-2:] = 1.0  # acts on one measured sample at most: no gain can be fitted
    y = 0.01 * np.random.default_rng(0).standard_normal(n)
    with pytest.raises(LogError, match="zero gain"):
        identify({"t": 0.1 * np.arange(n), "u": u, "y": y})


@pytest.mark.parametrize("n", [5, 6, 9, 2000])
@pytest.mark.parametrize("lam", [0.0, 1e-3, 4.2, 1e7])
def test_unit_spaced_smoothing_spline_equals_scipys(n, lam):
    """The vectorised fit is scipy's make_smoothing_spline at unit spacing, to the bit."""
    from scipy.interpolate import make_smoothing_spline

    from identification.spline import smoothing_spline_unit

    y = np.random.default_rng(n).normal(size=(n, 2)).cumsum(axis=0)
    got = smoothing_spline_unit(y, lam)
    for j in range(y.shape[1]):   # column by column: scipy < 1.12 takes a 1-D y only
        ref = make_smoothing_spline(np.arange(n, dtype=float), y[:, j], lam=lam)
        assert np.array_equal(got.t, ref.t) and got.k == ref.k == 3
        assert np.array_equal(got.c[:, j], ref.c)
