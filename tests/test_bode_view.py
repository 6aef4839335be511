"""Bode plots over the excited band, degenerate parts folded, continuous phase
(identification/bode_view.py), in the identification result's Bode data, ``bode.png`` and
the replay figure."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

from identification.bode_view import (
    bode_curve,
    bode_view,
    excited_band,
    fold_degenerate,
    relay_frequency,
)
from identification.identify import identify, identify_full
from identification.models import Model
from identification.synthetic import relay_experiment
from plc_runtime.programs import figures

matplotlib.use("Agg")

LAG3 = ((1.0,), tuple(np.poly([-1.0, -1.0, -1.0])), 0.5)


def _with_fast_lag(m: Model, tc: float) -> Model:
    """``m`` times 1/(1 + tc s), as the identification would give it (monic den)."""
    den = np.polymul(m.den, [tc, 1.0])
    return Model(tuple(np.asarray(m.num) / den[0]), tuple(den / den[0]), m.delay, "toztd")


def test_a_lag_far_below_the_sampling_interval_is_folded_away():
    base = Model((0.05,), (1.0, 0.1), 2.0, "toztd")
    m = _with_fast_lag(base, 1e-7)
    folded = fold_degenerate(m, h=0.1)
    assert len(folded.model.den) == 2 and folded.model.delay == 2.0
    assert folded.model.static_gain == pytest.approx(m.static_gain, rel=1e-9)
    w = np.geomspace(1e-3, 10.0, 50)
    assert np.allclose(folded.model.freqresp(w), m.freqresp(w), rtol=1e-5)
    (note,) = folded.notes
    assert note == "TOZTD: a lag of 1e-07 s (below 0.1 of h = 0.1 s) folded away"
    # a lag the record can show, an unknown sampling interval: nothing folded
    assert fold_degenerate(_with_fast_lag(base, 0.05), h=0.1).notes == []
    assert fold_degenerate(m, h=None).model is m


def test_a_fast_zero_and_a_fast_complex_pair_are_folded_too():
    den = np.polymul([1.0, 1.0], [1.0, 2e6, 1e14])  # a pair at 1e7 rad/s
    num = np.polymul([1e14], [1e-8, 1.0])            # a zero at 1e8 rad/s
    m = Model(tuple(num / den[0]), tuple(den / den[0]), 0.0, "soztd")
    f = fold_degenerate(m, h=0.01)
    assert len(f.model.den) == 2 and len(f.model.num) == 1 and len(f.notes) == 3
    assert f.model.static_gain == pytest.approx(m.static_gain, rel=1e-9)


def test_relay_frequency_and_the_band_a_decade_either_side_capped_at_nyquist():
    # an asymmetric relay: half-periods 2 s and 3 s, a full period of 5 s after the start
    times = [0.7, 2.0, 5.0, 7.0, 10.0, 12.0, 15.0, 17.0]
    w = relay_frequency(times)
    assert w == pytest.approx(2 * math.pi / 5.0)
    band = excited_band(times, h=0.1)
    assert (band.w_lo, band.w_hi, band.source) == (pytest.approx(w / 10),
                                                   pytest.approx(w * 10), "relay")
    assert excited_band(times, h=1.0).w_hi == pytest.approx(math.pi)  # Nyquist
    assert relay_frequency([1.0, 3.0]) == pytest.approx(math.pi / 2.0)  # one half-period
    assert relay_frequency([1.0], t_period=4.0) == pytest.approx(math.pi / 4.0)
    assert relay_frequency(None) is None and relay_frequency(["x"], t_period="y") is None
    # no switches: the first model's phase crossover centres the band
    lag3 = Model(*LAG3, "true")
    wu = lag3.ultimate()[1]
    crossover = excited_band(None, models=[lag3])
    assert crossover.source == "crossover" and crossover.w_centre == pytest.approx(wu)


def test_phase_is_continuous_and_right_at_low_frequency():
    w = np.geomspace(1e-3, 1e2, 4000)
    lag3 = Model(*LAG3, "true")
    _, phase = bode_curve(lag3, w)
    exact = np.degrees(np.unwrap(np.angle(lag3.freqresp(w))))
    assert np.allclose(phase, exact, atol=1e-6)
    assert np.max(np.abs(np.diff(phase))) < 10.0
    assert phase[-1] == pytest.approx(-3 * math.degrees(math.atan(100.0)) - math.degrees(50.0))
    assert bode_curve(Model((1.0,), (1.0, 0.0), 0.0), w[:1])[1][0] == pytest.approx(-90, abs=0.1)
    assert bode_curve(Model((-2.0,), (1.0, 1.0), 0.0), w[:1])[1][0] == pytest.approx(-180, abs=0.1)


@pytest.fixture(scope="module")
def lag3_identification():
    exp = relay_experiment(*LAG3, h=0.05, noise_sigma=0.002, seed=2)
    return exp, identify_full(exp, true_model=LAG3)


def test_the_result_bode_data_spans_the_excited_band(lag3_identification):
    exp, ident = lag3_identification
    w_r = relay_frequency(exp["meta"]["switch_times"], exp["meta"]["t_period"])
    for kind, m in {**ident.result["models"], "true": ident.result["true_model"]}.items():
        b = m["bode"]
        assert b["band"]["source"] == "relay", kind
        assert b["w"][0] == pytest.approx(w_r / 10) and b["w"][-1] == pytest.approx(w_r * 10)
        assert np.max(np.abs(np.diff(b["phase_deg"]))) < 30.0, kind  # no 360° jumps
        assert -200.0 < b["phase_deg"][0] < 10.0, kind
        assert isinstance(b["folded"], list)


def test_bode_png_spans_the_band_and_notes_a_folded_lag(tmp_path, lag3_identification):
    exp, ident = lag3_identification
    models = {k: dict(m) for k, m in ident.result["models"].items()}
    toz = Model(tuple(models["sotd"]["num"]), tuple(models["sotd"]["den"]),
                models["sotd"]["delay"])
    models["toztd"] = _with_fast_lag(toz, 1e-7).as_dict()
    figures.plot_bode(models, tmp_path / "bode.png", true_model=LAG3, meta=exp["meta"])
    ax_m, ax_p = figures.last_figures()["bode.png"].axes
    w_r = relay_frequency(exp["meta"]["switch_times"], exp["meta"]["t_period"])
    lo, hi = ax_p.get_xlim()
    assert lo == pytest.approx(w_r / 10) and hi == pytest.approx(w_r * 10)
    for line in ax_p.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        assert x.max() <= w_r * 10 * (1 + 1e-9)
    assert ax_p.get_ylim()[0] >= figures.PHASE_FLOOR_DEG
    texts = " ".join(t.get_text() for t in ax_p.texts)
    assert "TOZTD: a lag of 1e-07 s (below 0.1 of h = 0.05 s) folded away" in texts
    legend = [t.get_text() for t in ax_m.get_legend().get_texts()]
    assert any(t.startswith("relay frequency") for t in legend)


def test_replay_figure_spans_the_band(tmp_path, monkeypatch, lag3_identification):
    import matplotlib.pyplot as plt

    from identification.plot import plot_identification

    _, ident = lag3_identification
    shown = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (shown.append(fig), close(fig)))
    plot_identification(ident, tmp_path / "fit.png")
    assert (tmp_path / "fit.png").stat().st_size > 10_000
    ax_m = shown[-1].axes[2]
    band = ident.result["models"]["sotd"]["bode"]["band"]
    assert ax_m.get_xlim() == pytest.approx((band["w_lo"], band["w_hi"]))


def test_identify_without_switch_times_centres_on_the_chosen_model():
    exp = relay_experiment(*LAG3, h=0.05, noise_sigma=0.002, seed=2)
    exp["meta"] = {k: v for k, v in exp["meta"].items() if k not in ("switch_times",
                                                                       "t_period")}
    res = identify(exp, models=("sotd",))
    band = res["models"]["sotd"]["bode"]["band"]
    assert band["source"] == "crossover"
    view = bode_view({"m": Model(tuple(res["models"]["sotd"]["num"]),
                                 tuple(res["models"]["sotd"]["den"]),
                                 res["models"]["sotd"]["delay"])})
    assert view["band"]["w_centre"] == pytest.approx(band["w_centre"])
