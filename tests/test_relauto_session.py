"""RelAuto inside ``softplc run``: the autotune session stops the experiment when the worker
reports the tuning certain, or at its time limit when the worker never answers."""

from __future__ import annotations

import math
from typing import Any

import pytest

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config

PID = {"K": 0.2, "Ti": 2.0, "u_min": -10.0, "u_max": 10.0}
RELAUTO = {"design": "RelAuto", "relay_amplitude": 1.0, "noise_samples": 100,
           "timeout": 100.0, "auto_time_limit": 30.0}


def relauto_config(handoff: str = "process", out: Any = None, duration: float = 300.0,
                   index: int = 5, h: float = 0.02, noise: float = 0.01,
                   **program_overrides: Any):
    """AMIGO batch process ``index`` (5: e^{-s}/(1 + sT)^2 style, T_u ≈ 2.5 s) at its h,
    σ = 0.01 as in the batch, short validation, no baseline."""
    program = {"type": "autotune_session", "pv": "y", "cv": "u", "setpoint": 1.0,
               "pid": PID, "autotune": RELAUTO, "classic": False, "log": None,
               "validation": {"step": 0.2, "load": 0.0, "window": 10.0, "settle": 15.0}}
    program.update(program_overrides)
    runtime = {"clock": "sim", "duration": duration, "seed": 3, "handoff": handoff}
    if out is not None:
        runtime["out"] = str(out)
    return parse_config({
        "runtime": runtime,
        "image": [{"name": "y", "type": "REAL", "direction": "input", "initial": 0.0},
                  {"name": "u", "type": "REAL", "direction": "output", "initial": 0.0,
                   "safe": 0.0}],
        "io": [{"type": "sim_plant", "inputs": {"y": "y"}, "outputs": {"u": "u"},
                "u0": "image",
                "plant": {"type": "batch", "index": index, "noise_sigma": noise, "u0": 1.0}}],
        "tasks": [{"name": "control", "interval": h, "programs": [program]}],
    }, source="relauto.yaml")


def test_relauto_session_stops_on_certainty_and_applies_the_tuning():
    """End to end with the real worker process: the first certain checkpoint ends the
    experiment, its answer is the identification, the tuning is applied bumplessly."""
    executor = build_executor(relauto_config())
    report = executor.run()
    session = executor.tasks[0].programs[0]
    assert not report.faulted and "session finished" in report.stop_reason
    result = session.report()  # what result.json holds (the files: test_autotune_session)
    result["applied"] = session.results["new"]["applied"]
    info = result["relauto"]
    assert info["certain"] is True and info["stop"].startswith("certain at checkpoint")
    k = info["certain_checkpoint"]
    assert info["stop"] == f"certain at checkpoint {k}"
    assert 1.0 <= info["worst_ms"] <= info["threshold_ms"] == 2.0
    assert result["certainty"]["tuning"]["certain"] is True  # the answer: the identification
    assert info["nugap_bound"] > 0  # the model's bound stays reported beside it
    # the answer arrived before the time limit, after (not before) its checkpoint
    answer = next(a for a in info["answers"] if a["certain"])
    assert answer["checkpoint"] == k and answer["returned_s"] > answer["submitted_s"]
    meta = session.experiments["new"]["meta"]
    assert meta["duration_s"] < RELAUTO["auto_time_limit"]
    applied = result["applied"]
    assert (session.pid.K, session.pid.Ti) == (pytest.approx(applied["K"]),
                                               pytest.approx(applied["Ti"]))
    assert applied["K"] != PID["K"] and result["end"] == "finished"
    assert result["validation"]["new"]["status"] == "complete"
    from plc_runtime.programs.session_report import summary_text

    text = summary_text(result)
    assert f"RelAuto: stopped on certain at checkpoint {k} (tuning certain: worst M_s " in text
    assert "\ntuning certain: the suggested PI keeps M_s <= " in text


class SilentTicket:
    """A job the worker never answers: ``done()`` is False for ever and never waits."""

    error = None
    polls = 0

    def done(self) -> bool:
        SilentTicket.polls += 1
        return False

    @property
    def ok(self) -> bool:
        return False

    def result(self) -> Any:
        return None


class SilentHandoff:
    """A hand-off whose worker has hung: it takes jobs and never answers."""

    def __init__(self) -> None:
        self.payloads: list[dict[str, Any]] = []

    def bind_clock(self, clock: Any) -> None: ...

    def warm_up(self) -> None: ...

    def shutdown(self) -> None: ...

    def submit(self, fn: Any, payload: dict[str, Any]) -> SilentTicket:
        self.payloads.append(payload)
        return SilentTicket()


HUNG = {**RELAUTO, "auto_time_limit": 8.0, "auto_max_switches": 20}


def test_a_worker_that_never_answers_does_not_stall_the_scan():
    """The scan goes on; the experiment ends at its time limit; the final identification
    times out and the previous parameters stay in force (the documented safe reaction)."""
    handoff = SilentHandoff()
    cfg = relauto_config(handoff="none", identify_timeout=30.0, autotune=HUNG)
    executor = build_executor(cfg, handoff=handoff)
    report = executor.run()
    session = executor.tasks[0].programs[0]
    meta = session.experiments["new"]["meta"]
    assert meta["auto_stop"] == "time limit 8 s"
    assert 8.0 <= meta["duration_s"] < 8.0 + 5.0  # the first crossing after the limit
    # one checkpoint went out; the others were reached while it was still out (skipped)
    result = session.report()
    info = result["relauto"]
    assert info["certain"] is False and info["submitted"] == 1
    assert info["skipped_busy"] and info["unanswered"] == [1]
    assert len(handoff.payloads) == 2  # checkpoint 1, then the whole record
    assert handoff.payloads[1]["meta"]["duration_s"] == pytest.approx(meta["duration_s"])
    # every scan ran (the task time reached the identification timeout after the end)
    assert SilentTicket.polls > 1000
    assert result["end"] == "identification timeout"
    assert (session.pid.K, session.pid.Ti) == (PID["K"], PID["Ti"])
    assert any("no identification result within 30" in n for n in result["notes"])
    assert not report.faulted


def test_the_sessions_tuning_threshold_goes_with_every_job():
    handoff = SilentHandoff()
    cfg = relauto_config(handoff="none", identify_timeout=5.0, autotune=HUNG,
                         tuning_threshold_ms=1.8)
    build_executor(cfg, handoff=handoff).run()
    assert handoff.payloads and all(p["threshold_ms"] == 1.8 for p in handoff.payloads)


@pytest.mark.parametrize("value", [1.0, 0.5, "2", None])
def test_a_tuning_threshold_that_is_no_m_s_is_refused(value):
    with pytest.raises(ConfigError) as err:
        build_executor(relauto_config(handoff="none", tuning_threshold_ms=value))
    assert "programs[0].tuning_threshold_ms" in str(err.value)


@pytest.mark.parametrize(("autotune", "message"), [
    ({"design": "Rel2Ch2", "auto_time_limit": 60.0},
     "autotune.auto_time_limit: applies to design RelAuto only (design is Rel2Ch2)"),
    ({"design": "RelAuto", "auto_max_switches": 0}, "auto_max_switches: must be >= 1"),
    ({"design": "RelAuto", "auto_time_limit": -1.0}, "auto_time_limit: must be > 0"),
    ({"design": "RelAuto", "auto_time_limit": 500.0, "timeout": 400.0},
     "auto_time_limit: must be < timeout (400 s"),
    ({"design": "RelAuto", "noise_min": 2}, "noise_min: must be 0 (fixed length) or between"),
    ({"design": "RelAuto", "noise_min": 60, "noise_samples": 50},
     "noise_min: must be 0 (fixed length) or between 3 and noise_samples (50), got 60"),
    ({"design": "RelAuto", "ramp_time": math.inf}, "ramp_time: must be finite"),
    ({"design": "RelAuto", "x": 0.0}, "autotune.x: must be > 0"),
])
def test_relauto_configuration_errors_name_file_and_key(autotune, message):
    with pytest.raises(ConfigError) as err:
        build_executor(relauto_config(handoff="none", autotune=autotune))
    text = str(err.value)
    assert text.startswith("relauto.yaml:tasks[0].programs[0].autotune.") and message in text


def test_relauto_keys_reach_the_block():
    executor = build_executor(relauto_config(handoff="none", autotune={
        **RELAUTO, "auto_max_switches": 9, "noise_min": 30, "ramp_time": 0.0, "x": 0.05}))
    from plc_runtime.programs.autotune.experiment_step import make_tuner

    session = executor.tasks[0].programs[0]
    at = make_tuner(session.params, "new")
    assert (at.auto_max_switches, at.auto_time_limit, at.noise_min, at.ramp_time, at.x) == (
        9, RELAUTO["auto_time_limit"], 30, 0.0, 0.05)
    classic = make_tuner(session.params, "classic")  # the baseline keeps its own noise phase
    assert classic.noise_min == 0 and classic.x == 1.0


class LateTicket(SilentTicket):
    """Answers after ``polls`` polls (a worker slower than the relay's checkpoints)."""

    def __init__(self, result: dict[str, Any], polls: int) -> None:
        self._result, self._left = result, polls

    def done(self) -> bool:
        self._left -= 1
        return self._left < 0

    @property
    def ok(self) -> bool:
        return self.done()

    def result(self) -> Any:
        return self._result


class SlowHandoff(SilentHandoff):
    """The first job is answered certain, late; nothing else is ever answered."""

    CERTAIN = {"best": "fotd", "models": {"fotd": {"num": [1.0], "den": [1.0, 1.0],
                                                   "delay": 1.0}},
               "certainty": {"model": "fotd", "nugap_bound": 0.03, "certain": True,
                             "threshold": 0.1,
                             "tuning": {"certain": True, "worst_ms": 1.5, "threshold_ms": 2.0}},
               "tuning": {"model": "fotd", "pi": {"K": 0.5, "Ti": 3.0, "b": 1.0}},
               "experiment": {"duration": 1.0}}

    def submit(self, fn: Any, payload: dict[str, Any]) -> Any:
        self.payloads.append(payload)
        if len(self.payloads) == 1:
            return LateTicket(self.CERTAIN, polls=250)  # 5 s of scans at h = 20 ms
        return SilentTicket()


def test_a_late_certain_answer_names_its_own_checkpoint_and_its_tuning_is_applied(monkeypatch):
    # one (late) answer and no other: the confirmation by a previous answer is off here
    monkeypatch.setattr("plc_runtime.programs.relauto.CONFIRM", False)
    handoff = SlowHandoff()
    cfg = relauto_config(handoff="none", autotune={**HUNG, "auto_time_limit": 30.0})
    executor = build_executor(cfg, handoff=handoff)
    executor.run()
    session = executor.tasks[0].programs[0]
    result = session.report()
    info = result["relauto"]
    meta = session.experiments["new"]["meta"]
    assert info["certain"] and info["certain_checkpoint"] == 1 and meta["checkpoint"] > 1
    assert info["stop"] == (f"certain at checkpoint 1 (the answer arrived at checkpoint "
                            f"{meta['checkpoint']})")
    assert info["skipped_busy"] == list(range(2, meta["checkpoint"] + 1))
    assert len(handoff.payloads) == 1  # no second identification: the answer is the result
    assert (session.pid.K, session.pid.Ti) == (0.5, 3.0)
