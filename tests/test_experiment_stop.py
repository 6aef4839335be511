"""The statistical stop of the noise phase, the announced end, RelAuto's stop."""

from __future__ import annotations

import math
import random
from typing import Any

import pytest

from function_blocks.autotuner import Autotuner, Design, VarianceEstimator
from function_blocks.sequencer import DRIFT_CLEAR, DRIFT_KNOWN
from plant_sim.lti import LTIProcess


def fotd(k=1.0, T=1.0, L=0.5, h=0.02):
    p = LTIProcess([k], [T, 1.0], delay=L, h=h)
    p.reset(0.0)
    return p


def noise_phase_length(at: Autotuner, ys: list[float], h: float) -> int:
    for k, y in enumerate(ys):
        at(h, start=True, y=y, u0=0.0)
        if at.phase != "NOISE":  # the noise phase ended with this scan's sample
            at(h, start=True, y=ys[k + 1], u0=0.0)  # the relay's first scan: y0, drift, ε
            return k + 1
    raise AssertionError("the noise phase did not end")


# --- the noise phase's statistical stop -------------------------------------------------


def test_noise_phase_stops_at_the_floor_when_there_is_clearly_no_drift():
    h = 0.1
    rng = random.Random(3)
    ys = [0.01 * rng.gauss(0.0, 1.0) for _ in range(200)]
    n = noise_phase_length(Autotuner(noise_min=30, noise_samples=100), ys, h)
    # recompute the rule from the estimator alone: the first n >= 30 where the drift
    # test is clear either way
    est = VarianceEstimator(n_ready=10**6)
    expected = None
    for k, y in enumerate(ys, 1):
        est(h, y=y)
        if k >= 30:
            z = abs(est.drift_ls) / est.drift_se
            if z <= DRIFT_CLEAR or z >= DRIFT_KNOWN:
                expected = k
                break
    assert expected is not None and n == expected and 30 <= n < 100


def test_noise_phase_fixed_length_with_noise_min_zero_and_a_maximum_otherwise():
    h = 0.1
    rng = random.Random(5)
    ys = [0.01 * rng.gauss(0.0, 1.0) for _ in range(200)]
    assert noise_phase_length(Autotuner(noise_min=0, noise_samples=80), ys, h) == 80
    # a drift that stays ambiguous (1 < |a|/se < 10) runs the noise phase to its maximum
    slope = 0.01 * math.sqrt(12.0 / 100 ** 3) / h * 2.5  # ~2.5 standard errors at n = 100
    amb = [y + slope * k * h for k, y in enumerate(ys)]
    at = Autotuner(noise_min=30, noise_samples=60)
    n = noise_phase_length(at, amb, h)
    assert 30 <= n <= 60
    meta = at.experiment()["meta"]
    assert meta["noise_samples_used"] == n and meta["noise_min"] == 30


def test_a_clear_drift_is_followed_after_a_short_noise_phase():
    h = 0.1
    rng = random.Random(7)
    ys = [0.001 * rng.gauss(0.0, 1.0) + 0.01 * k * h for k in range(300)]
    at = Autotuner(noise_min=30, noise_samples=200)
    n = noise_phase_length(at, ys, h)
    assert n < 200
    assert at.drift == pytest.approx(0.01, rel=0.1)  # known to 10 % (|a|/se >= 10)


def test_the_statistical_stop_is_the_default_and_the_classic_keeps_its_fixed_phase():
    from function_blocks.classic_relay import ClassicRelayAutotuner
    from function_blocks.sequencer import NOISE_MIN_DEFAULT

    assert Autotuner().noise_min == NOISE_MIN_DEFAULT == 30
    assert ClassicRelayAutotuner().noise_min == 0  # the baseline as reference section 4


def run_noisy(seed: int, h: float = 0.02, sigma: float = 0.01, **kw: Any) -> dict:
    """A Rel2Ch0 experiment on a slow FOTD with white noise; the experiment dict."""
    at = Autotuner(design="Rel2Ch0", noise_samples=100, **kw)
    p = fotd(T=2.0, L=0.5, h=h)
    rng = random.Random(seed)
    y = p.output
    for _ in range(20000):
        at(h, start=True, y=y + sigma * rng.gauss(0.0, 1.0), u0=0.0)
        if not at.active:
            break
        y = p.step(at.u)
    assert at.done
    return at.experiment()


def test_sigma_goes_on_learning_until_switch_one_after_a_short_noise_phase():
    exp = run_noisy(11)
    m = exp["meta"]
    n0 = m["noise_samples_used"]
    assert 30 <= n0 < 100 and exp["phase"].count("NOISE") == n0
    # σ_η (only σ_η) learnt on, from the one-step difference, to noise_samples samples
    # before switch 1; ε follows it; y0 stays the noise phase's mean
    assert m["sigma_samples"] == 100
    t_sw1 = m["switch_times"][0]
    assert sum(1 for t in exp["t"] if t < t_sw1) > 100
    est = VarianceEstimator(n_ready=10**6)
    h = m["h"]
    for k in range(101):  # the noise phase, the relay's first scan (not fed), the rest
        if k != n0:
            est(h, y=exp["y"][k])
    assert m["noise_sigma"] == pytest.approx(est.sigma, rel=1e-12)
    assert m["hysteresis"] == pytest.approx(3.0 * est.sigma, rel=1e-12)
    assert m["y0"] == pytest.approx(sum(exp["y"][:n0]) / n0, rel=1e-12)
    # a fixed-length phase learns nothing after it
    fixed = run_noisy(11, noise_min=0)["meta"]
    assert fixed["noise_samples_used"] == fixed["sigma_samples"] == 100


def test_the_refined_hysteresis_spreads_like_the_full_phase_not_like_30_samples():
    short, refined = [], []
    for seed in range(30):
        exp = run_noisy(seed)
        n0 = exp["meta"]["noise_samples_used"]
        est = VarianceEstimator(n_ready=10**6)
        for y in exp["y"][:n0]:
            est(0.02, y=y)
        short.append(est.sigma / 0.01)
        refined.append(exp["meta"]["noise_sigma"] / 0.01)

    def spread(v: list[float]) -> float:
        m = sum(v) / len(v)
        return math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))

    # relative standard error ≈ 0.87/√n: 0.16 at n = 30, 0.087 at n = 100
    assert spread(refined) < 0.75 * spread(short)
    assert spread(refined) < 0.12


def test_noise_min_is_validated_at_the_start():
    at = Autotuner(noise_min=2)
    at(0.1, start=True, y=0.0)
    assert at.aborted and "noise_min" in at.abort_reason


# --- the announced end ------------------------------------------------------------------


def run_design(design: str, h: float = 0.02, **kw: Any) -> Autotuner:
    at = Autotuner(design=design, noise_samples=20, ramp_time=0.0, **kw)
    p = fotd(h=h)
    y = p.output
    for _ in range(20000):
        at(h, start=True, y=y, u0=0.0)
        if not at.active:
            break
        y = p.step(at.u)
    return at


def test_expected_end_is_announced_at_the_relay_start_and_refined_at_every_switch():
    at = run_design("Rel3Ch0")
    preds = at.experiment()["meta"]["predictions"]
    assert [p["event"] for p in preds] == ["relay start", "switch 1", "switch 2", "switch 3"]
    assert math.isnan(preds[0]["end_s"])  # no time scale measured yet: nothing promised
    assert all(p["end_s"] >= p["at_s"] for p in preds[1:])
    # noise free: at switch 2 the high level is still a guess (γ × the low one); once
    # both levels have been observed (switch 3) the promise is kept to 5 %
    end = at.elapsed_s
    assert preds[2]["end_s"] == pytest.approx(end, rel=0.15)
    assert preds[3]["end_s"] == pytest.approx(end, rel=0.05)


# --- RelAuto ---------------------------------------------------------------------------


def test_relauto_design_name():
    d = Design.parse("RelAuto")
    assert d.auto and str(d) == "RelAuto" and Design.parse("relauto") == d
    assert not Design.parse("Rel2Ch0").auto


def drive_auto(at: Autotuner, certain_at: int | None = None, h: float = 0.02) -> list[int]:
    """Run RelAuto on an FOTD; set ``certain`` once checkpoint ``certain_at`` is reached.
    Returns the checkpoints seen (in order)."""
    p = fotd(h=h)
    y = p.output
    seen: list[int] = []
    for _ in range(40000):
        at(h, start=True, y=y, u0=0.0)
        if at.checkpoint and (not seen or seen[-1] != at.checkpoint):
            seen.append(at.checkpoint)
        if certain_at is not None and at.checkpoint >= certain_at:
            at.certain = True
        if not at.active:
            break
        y = p.step(at.u)
    return seen


def test_relauto_stops_in_the_scan_the_model_is_reported_certain():
    at = Autotuner(design="RelAuto", noise_samples=20, ramp_time=0.0, auto_max_switches=8)
    seen = drive_auto(at, certain_at=2)
    meta = at.experiment()["meta"]
    assert at.done and not at.aborted
    assert seen == [1, 2] and meta["auto_stop"].startswith("certain")
    # it ended right after the input was set (the next scan), not at a later crossing
    assert at.elapsed_s - meta["t_end_crossing"] < 3 * 0.02


def test_relauto_without_certainty_ends_at_max_switches_or_the_time_limit():
    at = Autotuner(design="RelAuto", noise_samples=20, ramp_time=0.0, auto_max_switches=4)
    seen = drive_auto(at)
    meta = at.experiment()["meta"]
    assert seen == [1, 2, 3, 4] and at.done and "auto_max_switches" in meta["auto_stop"]
    assert at.switches == 4 and len(meta["switch_times"]) == 4
    assert meta["t_end_crossing"] == pytest.approx(at.elapsed_s)

    lim = Autotuner(design="RelAuto", noise_samples=20, ramp_time=0.0, auto_max_switches=8,
                    auto_time_limit=6.0)
    drive_auto(lim)
    m2 = lim.experiment()["meta"]
    assert lim.done and "time limit" in m2["auto_stop"]
    # it ends at the first crossing after the limit (a complete record)
    assert lim.elapsed_s >= 6.0 and m2["t_end_crossing"] == pytest.approx(lim.elapsed_s)
    assert all(p["end_s"] == 6.0 for p in m2["predictions"])


# --- the program: checkpoints through the hand-off, the scan never waits ------------------


class StubTicket:
    def __init__(self, result: Any, ready_after: int) -> None:
        self._result, self._left = result, ready_after
        self.error = None

    def done(self) -> bool:  # never blocks: counts polls instead of waiting
        self._left -= 1
        return self._left < 0

    @property
    def ok(self) -> bool:
        return self.done()

    def result(self) -> Any:
        return self._result


class StubHandoff:
    """Answers each checkpoint after 3 polls; certain from checkpoint ``certain_from``."""

    def __init__(self, certain_from: int | None) -> None:
        self.certain_from = certain_from
        self.payloads: list[dict[str, Any]] = []

    def submit(self, fn: Any, payload: dict[str, Any]) -> StubTicket:
        self.payloads.append(payload)
        k = len(self.payloads)
        result: dict[str, Any] = {"best": "sotd", "models": {}}
        if self.certain_from is not None:
            certain = k >= self.certain_from
            result["certainty"] = {"model": "sotd", "nugap_bound": 0.01 if certain else 0.2,
                                   "certain": certain, "threshold": 0.05,
                                   "tuning": {"certain": certain, "threshold_ms": 2.0,
                                              "worst_ms": 1.5 if certain else 2.5}}
        return StubTicket(result, ready_after=3)


class Ctx:
    def __init__(self, handoff: Any, h: float) -> None:
        self.handoff, self.dt, self.now = handoff, h, 0.0
        self.image: dict[str, float] = {"y": 0.0, "u": 0.0}
        self.stopped = False

    def request_stop(self, reason: str) -> None:
        self.stopped = True


def run_program(handoff: Any, **kw: Any) -> Any:
    from plc_runtime.programs.autotune import ExperimentRun

    h = 0.02
    at = Autotuner(design="RelAuto", noise_samples=20, ramp_time=0.0, **kw)
    prog = ExperimentRun("y", "u", 0.0, at)
    ctx = Ctx(handoff, h)
    p = fotd(h=h)
    for _ in range(40000):
        ctx.image["y"] = p.output
        prog.run(ctx)
        if ctx.stopped:
            break
        p.step(ctx.image["u"])
        ctx.now += h
    return prog


def test_relauto_program_stops_on_the_first_certain_answer(monkeypatch):
    # the hand-off mechanism; the stub's answers carry no models, so the confirmation
    # against the previous answer (relauto.CONFIRM, tests/test_relauto_confirm.py) is off
    monkeypatch.setattr("plc_runtime.programs.relauto.CONFIRM", False)
    handoff = StubHandoff(certain_from=2)
    prog = run_program(handoff, auto_max_switches=8)
    meta = prog.experiment["meta"]
    assert meta["auto_stop"] == "certain at checkpoint 2"
    assert prog.certain_result["certainty"]["tuning"]["certain"] is True
    assert [e["certain"] for e in prog.auto_results] == [False, True]
    # each payload is the record up to its checkpoint's crossing (a complete RelK)
    p1 = handoff.payloads[0]["meta"]
    assert p1["checkpoint"] == 1 and len(p1["switch_times"]) == 1
    assert p1["t_end_crossing"] == pytest.approx(p1["duration_s"])


def test_relauto_program_treats_a_missing_certainty_as_not_certain():
    prog = run_program(StubHandoff(certain_from=None), auto_max_switches=3)
    meta = prog.experiment["meta"]
    assert prog.certain_result is None and "auto_max_switches" in meta["auto_stop"]
    assert prog.auto_results and not any(e["certain"] for e in prog.auto_results)


def test_relauto_program_without_a_handoff_runs_to_its_limit():
    prog = run_program(None, auto_max_switches=2)
    assert "auto_max_switches" in prog.experiment["meta"]["auto_stop"]
    assert prog.auto_results == []


# --- the exponential start's hit on the raw deviation: the configuration's key ----------


def test_ramp_hit_samples_reaches_the_block_through_the_configuration():
    """`autotune: {ramp_hit_samples: 2}` of the experiment program is the block's input;
    on a process 20× more sensitive than Δu suits the raw hit cuts the amplitude that the
    hit on the low-passed signal leaves larger (batch process 1, 100-scan ramp)."""
    from plant_sim import amigo_batch
    from plc_runtime.apps.batch import run_experiment

    entry = amigo_batch()[0]
    tu = 2 * math.pi / entry.process().ultimate()[1]
    amps = {}
    for m in (0, 2):
        params = {"design": "Rel2Ch0", "relay_amplitude": 20.0, "ramp_hit_samples": m,
                  "timeout": 200 * tu}
        exp, _ = run_experiment(1, entry.h, 0.01, 0, params, classic=False,
                                max_time=220 * tu)
        meta = exp["meta"]
        assert meta["done"] and meta["ramp_hit_samples"] == m
        assert math.isnan(meta["t_ramp_hit"]) == (m == 0)
        amps[m] = meta["relay_amplitude"]
    assert amps[2] < amps[0] < 20.0


def test_ramp_hit_samples_is_checked_by_the_configuration():
    from plc_runtime.config.schema import ConfigError
    from plc_runtime.programs.autotune import AUTOTUNE_PARAMS

    with pytest.raises(ConfigError, match=r"autotune\.ramp_hit_samples: must be >= 0"):
        AUTOTUNE_PARAMS.check({"ramp_hit_samples": -1}, "program.autotune")
    assert AUTOTUNE_PARAMS.check({"ramp_hit_samples": 3}, "p")["ramp_hit_samples"] == 3
