"""The autotune session end to end on a small FOTD plant, and its safe reactions."""

import json
import math

import numpy as np
import pytest

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config


def session_config(out, handoff="process", **program_overrides):
    program = {
        "type": "autotune_session", "pv": "y", "cv": "u", "load": "d", "setpoint": 1.0,
        "pid": {"K": 0.3, "Ti": 15.0, "u_min": -10.0, "u_max": 10.0},
        "autotune": {"design": "Rel2Ch2", "relay_amplitude": 0.5, "noise_samples": 50,
                     "timeout": 400.0},
        "validation": {"step": 0.2, "load": -0.2, "window": 60.0, "settle": 60.0},
        "classic": True,
    }
    program.update(program_overrides)
    return parse_config({
        "runtime": {"clock": "sim", "duration": 3000.0, "seed": 3, "handoff": handoff,
                    "out": str(out)},
        "image": [{"name": "y", "type": "REAL", "direction": "input", "initial": 0.0},
                  {"name": "u", "type": "REAL", "direction": "output", "initial": 0.0,
                   "safe": 0.0},
                  {"name": "d", "type": "REAL", "direction": "output", "initial": 0.0,
                   "safe": 0.0}],
        "io": [{"type": "sim_plant", "inputs": {"y": "y"}, "outputs": {"u": "u"}, "load": "d",
                "u0": "image",
                "plant": {"type": "tf", "num": [1.0], "den": [5.0, 1.0], "delay": 1.0,
                          "noise_sigma": 0.005, "u0": 1.0}}],
        "tasks": [{"name": "control", "interval": 0.05, "programs": [program]}],
    }, source="test_session.yaml")


@pytest.fixture(scope="module")
def session_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("session")
    executor = build_executor(session_config(out))
    report = executor.run()
    return executor, report, out


def test_session_runs_to_the_end_and_writes_the_report(session_run):
    executor, report, out = session_run
    assert not report.faulted
    assert "session finished" in report.stop_reason
    result = json.loads((out / "result.json").read_text())
    assert set(result["models"]) == {"fotd", "sotd", "soztd", "toztd"}
    assert set(result["validation"]) == {"old", "new", "classic"}
    for name in ("experiment.csv", "experiment.meta.json", "experiment.png", "bode.png",
                 "validation.png", "classic_experiment.csv"):
        assert (out / name).stat().st_size > 0, name
    header = (out / "experiment.csv").read_text().splitlines()[0]
    assert header.split(",")[:4] == ["t", "u", "y", "phase"]


def test_identified_model_is_close_to_the_true_fotd(session_run):
    _, _, out = session_run
    result = json.loads((out / "result.json").read_text())
    fotd = result["models"]["fotd"]
    gain = fotd["num"][-1] / fotd["den"][-1]
    assert gain == pytest.approx(1.0, rel=0.1)
    assert fotd["delay"] == pytest.approx(1.0, abs=0.25)
    assert fotd["nugap"] < 0.1


def test_new_parameters_are_applied_and_beat_the_cautious_ones(session_run):
    executor, _, out = session_run
    result = json.loads((out / "result.json").read_text())
    applied = result["applied"]
    session = executor.tasks[0].programs[0]
    assert session.pid.K == pytest.approx(applied["K"])
    assert session.pid.Ti == pytest.approx(applied["Ti"])
    val = result["validation"]
    assert val["new"]["iae_load"] < val["old"]["iae_load"]


def test_parameter_change_and_mode_returns_are_bumpless(session_run):
    executor, _, _ = session_run
    session = executor.tasks[0].programs[0]
    # Between consecutive scans of the new-parameter validation the output moves only by
    # the controller's own dynamics and the planned steps. (The moments of the parameter
    # change and of the mode switches lie outside this window: see the next test.)
    trace = session.validations["new"].trace
    du = np.abs(np.diff(trace["u"]))
    # the setpoint step (b=1 or b=0) and the load step are the only planned jumps
    assert np.sort(du)[-3] < 0.2


def test_no_handoff_keeps_the_previous_parameters(tmp_path):
    executor = build_executor(session_config(tmp_path, handoff="none", classic=False))
    report = executor.run()
    assert not report.faulted
    session = executor.tasks[0].programs[0]
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0)
    result = json.loads((tmp_path / "result.json").read_text())
    assert any("not identified" in n for n in result["notes"])


def test_experiment_abort_returns_to_auto_with_previous_parameters(tmp_path):
    cfg = session_config(tmp_path, handoff="none", classic=False,
                         autotune={"design": "Rel2Ch2", "relay_amplitude": 0.5,
                                   "noise_samples": 50, "y_max": 1.01})
    executor = build_executor(cfg)
    executor.run()
    session = executor.tasks[0].programs[0]
    assert session.pid.mode == "AUTO"
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0)
    assert any("aborted" in n for n in session.notes)
    assert math.isfinite(session.pid.u)


@pytest.mark.parametrize("override, key", [
    ({"autotune": {"design": "Rel2X"}}, "autotune.design"),
    ({"apply": "maybe"}, "apply"),
    ({"pid": {"K": -1.0, "Ti": 1.0}}, "pid.K"),
    ({"true_model": [1, 2]}, "true_model"),
    ({"colour": "red"}, "colour"),
    ({"apply": "confirm"}, "apply"),  # without a confirm variable it could never apply
])
def test_bad_session_configuration_names_the_key(tmp_path, override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        build_executor(session_config(tmp_path, **override))


def _with_spool(cfg, spool):
    cfg.runtime.handoff = "spool"
    cfg.runtime.spool = str(spool)
    return cfg


def test_session_through_the_spool_worker(tmp_path):
    """handoff: spool — the experiment goes to a directory served by the worker service
    (here its SpoolWorker in a thread, as `softplc worker --spool DIR` runs it)."""
    import threading

    from identification.worker import SpoolWorker

    spool = tmp_path / "spool"
    worker = SpoolWorker(spool, poll=0.01)
    thread = threading.Thread(target=worker.run, daemon=True)
    thread.start()
    try:
        cfg = _with_spool(session_config(tmp_path / "out", classic=False), spool)
        executor = build_executor(cfg)
        executor.run()
    finally:
        worker.stop_event.set()
        thread.join(5)
    session = executor.tasks[0].programs[0]
    applied = session.results["new"]["applied"]
    assert worker.processed == 1
    assert (session.pid.K, session.pid.Ti) == (pytest.approx(applied["K"]),
                                               pytest.approx(applied["Ti"]))
    assert (session.pid.K, session.pid.Ti) != (0.3, 15.0)


def test_no_worker_on_the_spool_keeps_the_parameters(tmp_path):
    """Simulated time: the ticket is due after the virtual latency, then waits (wall time,
    here shortened to 0.3 s) for a result that never comes: a failed ticket, old PI kept.
    (In real time the session's identify_timeout, in task time, does the same.)"""
    cfg = _with_spool(session_config(tmp_path / "out", classic=False), tmp_path / "spool")
    executor = build_executor(cfg)
    executor.handoff.sim_wait_s = 0.3
    executor.run()
    session = executor.tasks[0].programs[0]
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0)
    assert any("identification failed: no result" in n and "worker running" in n
               for n in session.notes)
    assert list((tmp_path / "spool" / "in").glob("*.json"))  # the job waits for a worker


def test_realtime_identify_timeout_keeps_the_parameters(tmp_path):
    """Real time (×100): no worker serves the spool; after identify_timeout s of task time
    the session gives up, keeps the previous PI in AUTO, and finishes."""
    cfg = _with_spool(session_config(tmp_path / "out", classic=False, identify_timeout=30.0),
                      tmp_path / "spool")
    cfg.runtime.clock = "realtime"
    cfg.runtime.speedup = 100.0
    executor = build_executor(cfg)
    report = executor.run()
    session = executor.tasks[0].programs[0]
    assert "session finished" in report.stop_reason
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0) and session.pid.mode == "AUTO"
    assert any("no identification result within 30" in n for n in session.notes)


@pytest.mark.parametrize("bad_result", [["not", "a", "mapping"], None,
                                        {"best": "fotd", "tuning": ["pi"]}])
def test_malformed_worker_result_keeps_the_parameters_and_finishes(tmp_path, monkeypatch,
                                                                   bad_result):
    """A worker (e.g. over the spool) that answers ok with a result of the wrong shape: the
    session keeps the previous PI in AUTO and finishes - no exception in the scan."""
    import concurrent.futures as cf

    import plc_runtime.programs.autotune as ap
    from plc_runtime.core.handoff import JobHandoff

    monkeypatch.setattr(ap.handoff, "identify_job", lambda payload: bad_result)
    pool = cf.ThreadPoolExecutor(1)
    executor = build_executor(session_config(tmp_path, classic=False),
                              handoff=JobHandoff(pool, sim_latency_s=0.5))
    report = executor.run()
    pool.shutdown()
    session = executor.tasks[0].programs[0]
    assert not report.faulted and "session finished" in report.stop_reason
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0) and session.pid.mode == "AUTO"
    assert any("previous parameters kept" in n for n in session.notes)


def test_a_task_fault_ends_the_session_with_safe_outputs(tmp_path):
    """Once the task faults its programs stop running: the session must not wait for the
    duration (or forever without one); it ends the run and still writes its report."""

    class Crash:
        name = "crash"

        def run(self, ctx):
            if ctx.now >= 100.0:
                raise RuntimeError("bug in another program")

        def on_fault(self, ctx):
            pass

        def close(self):
            pass

    cfg = session_config(tmp_path, handoff="none", classic=False)
    cfg.runtime.duration = None
    executor = build_executor(cfg, max_scans=20_000)  # 1000 s: the guard of this test
    executor.tasks[0].programs.append(Crash())
    report = executor.run()
    assert report.faulted
    assert "task fault" in report.stop_reason
    assert report.end_time_s == pytest.approx(100.0, abs=0.1)
    assert executor.image["u"] == 0.0  # the safe value
    result = json.loads((tmp_path / "result.json").read_text())
    assert any("task fault" in n for n in result["notes"])


def _confirm_run(tmp_path, monkeypatch, confirm_after):
    """A session with apply: confirm; a helper program plays the operator, who sets the
    confirm variable ``confirm_after`` s after the session started waiting (None: never)."""
    import concurrent.futures as cf

    import plc_runtime.programs.autotune as ap
    from plc_runtime.core.handoff import JobHandoff
    from plc_runtime.core.image import ImageVar

    monkeypatch.setattr(ap.handoff, "identify_job", lambda payload: {
        "best": "fotd", "tuning": {"pi": {"K": 0.8, "Ti": 6.0}}})
    cfg = session_config(tmp_path, classic=False, apply="confirm", confirm="ok",
                         confirm_timeout=30.0)
    cfg.image.append(ImageVar("ok", "BOOL", False, "memory"))
    pool = cf.ThreadPoolExecutor(1)
    executor = build_executor(cfg, handoff=JobHandoff(pool, sim_latency_s=0.5))
    session = executor.tasks[0].programs[0]
    waiting = []

    class Operator:
        name = "operator"

        def run(self, ctx):
            if session.state == ap.CONFIRM:
                waiting.append((ctx.now, session.pid.K, session.pid.Ti))
                if confirm_after is not None and ctx.now - waiting[0][0] >= confirm_after:
                    ctx.image["ok"] = True

        def on_fault(self, ctx):
            pass

        def close(self):
            pass

    executor.tasks[0].programs.insert(0, Operator())
    report = executor.run()
    pool.shutdown()
    return report, session, waiting


def test_confirm_mode_applies_only_after_the_operator_confirms(tmp_path, monkeypatch):
    report, session, waiting = _confirm_run(tmp_path, monkeypatch, confirm_after=10.0)
    assert not report.faulted and "session finished" in report.stop_reason
    assert waiting[-1][0] - waiting[0][0] == pytest.approx(10.0, abs=0.06)
    assert all((k, ti) == (0.3, 15.0) for _, k, ti in waiting)  # nothing applied meanwhile
    assert (session.pid.K, session.pid.Ti) == (0.8, 6.0) and session.pid.mode == "AUTO"
    assert set(session.validations) == {"old", "new"}
    assert session.validations["new"].params["K"] == 0.8


def test_a_confirm_left_true_does_not_approve_the_next_suggestion(tmp_path, monkeypatch):
    """The operator's TRUE from before the suggestion arrived is no confirmation of it."""
    import plc_runtime.programs.autotune as ap

    real_next = ap.AutotuneSession._next

    def next_and_hold_true(self, ctx, note=""):
        real_next(self, ctx, note)
        if self.state == ap.CONFIRM:
            ctx.image["ok"] = True  # still TRUE from an earlier confirmation

    monkeypatch.setattr(ap.AutotuneSession, "_next", next_and_hold_true)
    report, session, waiting = _confirm_run(tmp_path, monkeypatch, confirm_after=None)
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0)
    assert any("not confirmed within 30" in n for n in session.notes)


def test_confirm_mode_without_confirmation_keeps_the_parameters(tmp_path, monkeypatch):
    report, session, waiting = _confirm_run(tmp_path, monkeypatch, confirm_after=None)
    assert not report.faulted and "session finished" in report.stop_reason
    assert waiting[-1][0] - waiting[0][0] == pytest.approx(30.0, abs=0.06)
    assert (session.pid.K, session.pid.Ti) == (0.3, 15.0) and session.pid.mode == "AUTO"
    assert any("not confirmed within 30" in n for n in session.notes)
    assert "new" not in session.validations


def test_output_is_continuous_at_the_parameter_change_and_the_mode_switches(tmp_path,
                                                                           monkeypatch):
    """Scan by scan around the moments that could bump: AUTO -> TUNING at the experiment
    start, TUNING -> AUTO at its end, and the application of new K, Ti and b (b = 0.5: a
    non-bumpless change would move u by K(b·r - y) ≈ -0.4 at once)."""
    import concurrent.futures as cf

    import plc_runtime.programs.autotune as ap
    from plc_runtime.core.handoff import JobHandoff

    monkeypatch.setattr(ap.handoff, "identify_job", lambda payload: {
        "best": "fotd", "tuning": {"pi": {"K": 0.8, "Ti": 6.0, "b": 0.5}}})
    pool = cf.ThreadPoolExecutor(1)
    executor = build_executor(session_config(tmp_path, classic=False),
                              handoff=JobHandoff(pool, sim_latency_s=0.5))
    session = executor.tasks[0].programs[0]
    rows = []

    class Spy:
        name = "spy"

        def run(self, ctx):
            rows.append((session.plan[0][0], session.pid.mode, session.pid.K, ctx.image["u"]))

        def on_fault(self, ctx):
            pass

        def close(self):
            pass

    executor.tasks[0].programs.append(Spy())
    executor.run()
    pool.shutdown()
    assert (session.pid.K, session.pid.Ti, session.pid.b) == (0.8, 6.0, 0.5)
    jumps = {}
    for prev, cur in zip(rows, rows[1:], strict=False):
        for what, i in (("mode", 1), ("K", 2)):
            if prev[i] != cur[i]:
                jumps[(what, prev[i], cur[i])] = abs(cur[3] - prev[3])
    assert set(jumps) == {("mode", "AUTO", "TUNING"), ("mode", "TUNING", "AUTO"),
                          ("K", 0.3, 0.8)}
    assert all(du < 0.02 for du in jumps.values()), jumps
