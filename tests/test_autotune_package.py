"""The autotune package's contracts: step names, the plan's transitions, console lines
through logging, every key declared, the worker result's null parts."""

from __future__ import annotations

import logging
import re
from pathlib import Path

import pytest

from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import ConfigError, parse_config
from plc_runtime.programs.autotune.report import SessionRecord, worker_part
from plc_runtime.programs.autotune.steps import Next, Plan, Step
from plc_runtime.programs.progress import CONSOLE, is_console
from tests.test_autotune_session import session_config

ROOT = Path(__file__).resolve().parents[1]


def _without_cli_logging():
    from plc_runtime.apps.cli import _StdoutHandler

    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, _StdoutHandler):
            root.removeHandler(handler)
    logging.getLogger("plc_runtime.programs.autotune").setLevel(logging.NOTSET)


@pytest.fixture
def cli_logging():
    """No stdout handler of an earlier in-process ``softplc`` main(), before and after."""
    _without_cli_logging()
    yield
    _without_cli_logging()


def test_the_steps_keep_the_names_the_operator_sees():
    import plc_runtime.programs.autotune as ap

    assert [s.value for s in Step] == ["SETTLE", "VALIDATE", "WAIT", "AUTOTUNE", "IDENTIFY",
                                       "CONFIRM", "FINISH"]
    assert ap.CONFIRM == "CONFIRM" and ap.SETTLE == "SETTLE" and ap.WAIT == "WAIT"
    assert f"{Step.AUTOTUNE}" == "AUTOTUNE" and Step.IDENTIFY.lower() == "identify"


def test_the_plan_moves_on_skips_and_ends_early():
    plan = Plan(operator_start=True, classic=True)
    assert plan.names()[:5] == ["SETTLE initial", "VALIDATE old", "SETTLE old", "WAIT new",
                                "AUTOTUNE new"]
    assert plan.names()[-1] == "FINISH" and len(plan) == 15
    for _ in range(4):
        plan.advance()
    assert (plan.step, plan.label) == (Step.AUTOTUNE, "new")
    plan.skip(Step.IDENTIFY)  # RelAuto's certain answer is the identification
    assert plan[1] == (Step.CONFIRM, "new")
    plan.skip(Step.IDENTIFY)  # only the step right after, only that one
    assert plan[1] == (Step.CONFIRM, "new")
    plan.end_early()
    assert plan.names() == ["AUTOTUNE new", "FINISH"]
    assert plan.advance() == (Step.FINISH, "")
    without = Plan(operator_start=False, classic=False)
    assert Step.WAIT not in [s for s, _ in without] and len(without) == 9
    assert without.remaining(10.0, {Step.SETTLE: 60.0, Step.VALIDATE: 180.0}) == (
        50.0 + 180.0 + 60.0 + 60.0 + 180.0)


def test_faceplate_state_is_a_plain_string(tmp_path):
    session = build_executor(session_config(tmp_path, handoff="none")).tasks[0].programs[0]
    state = session.faceplate_state()
    assert type(state["state"]) is str and state["state"] == "SETTLE"
    assert state["step"] == "initial" and state["waiting"] == ""
    assert session.faceplate_info()[1]["plan"][0] == "SETTLE initial"


def test_console_lines_are_log_records_not_prints(cli_logging, tmp_path, capsys, caplog):
    cfg = session_config(tmp_path, handoff="none", classic=False)
    cfg.runtime.duration = 100.0  # settle initial, then validate old
    executor = build_executor(cfg)
    with caplog.at_level(logging.INFO, logger="plc_runtime.programs.autotune"):
        executor.run()
    lines = [r.getMessage() for r in caplog.records if is_console(r)]
    assert lines[:2] == ["t=     0.0 s  settle initial (PI K=0.3, Ti=15)",
                         "t=    60.0 s  validate old"]
    assert all(r.name == "plc_runtime.programs.autotune.session" for r in caplog.records
               if is_console(r) and r.getMessage().startswith("t="))
    out = capsys.readouterr().out.splitlines()
    assert not [line for line in out if line.startswith("t=")]  # no print of its own


def test_the_cli_shows_console_records_on_stdout_as_they_are(cli_logging, capsys):
    from plc_runtime.apps.cli import setup_logging

    setup_logging(0)
    setup_logging(0)  # a second main() in the same process: still one line per record
    log = logging.getLogger("plc_runtime.programs.autotune.session")
    log.info("t=  1500.2 s  autotune new", extra=CONSOLE)
    log.info("not a console line")
    logging.getLogger("elsewhere").warning("a warning")
    out = capsys.readouterr().out
    assert out == "t=  1500.2 s  autotune new\n"


def test_the_demo_prints_its_steps_through_the_cli(cli_logging, tmp_path, capsys):
    from plc_runtime.apps.cli import main

    cfg = tmp_path / "demo.yaml"
    cfg.write_text((ROOT / "configs" / "double_tank.yaml").read_text())
    assert main(["run", str(cfg), "--out", str(tmp_path / "out"), "--duration", "301"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "t=     0.0 s  settle initial (PI K=10, Ti=50)" in lines
    assert "t=   300.0 s  validate old" in lines


def _experiment(**program):
    entry = {"type": "experiment", "pv": "y", "cv": "u", **program}
    return build_executor(parse_config({
        "runtime": {"clock": "sim", "duration": 1.0, "handoff": "none"},
        "image": [{"name": "y", "type": "REAL", "direction": "input"},
                  {"name": "u", "type": "REAL", "direction": "output"}],
        "tasks": [{"name": "t", "interval": 0.1, "programs": [entry]}]}, source="x"))


@pytest.mark.parametrize("program, message", [
    ({"colour": "red"}, "programs[0].colour: unknown key (allowed: autotune, classic, cv, pv, "
                        "true_model, u0)"),
    ({"autotune": {"relay_amplitude": 0.0}}, "programs[0].autotune.relay_amplitude: must be "
                                             "> 0"),
    ({"autotune": {"chirp_amplitude": "big"}}, "programs[0].autotune.chirp_amplitude: must be "
                                               "a number"),
    ({"autotune": {"desing": "Rel2Ch2"}}, "programs[0].autotune.desing: unknown key"),
    ({"u0": "zero"}, "programs[0].u0: must be a number"),
])
def test_experiment_keys_are_declared_and_checked(program, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        _experiment(**program)


def test_experiment_passes_only_the_given_keys_to_the_block():
    run = _experiment(classic=True, autotune={"relay_amplitude": 0.5, "design": "Rel2Ch2"})
    tuner = run.tasks[0].programs[0].tuner
    assert tuner.relay_amplitude == 0.5
    assert tuner.noise_min == 0 and tuner.x == 1.0  # the classic block's own defaults
    ours = _experiment(autotune={"design": "RelAuto", "auto_max_switches": 4})
    assert ours.tasks[0].programs[0].tuner.auto_max_switches == 4


@pytest.mark.parametrize("override, message", [
    ({"units": {"pv": "m", "speed": "m/s"}}, "units.speed: unknown key (allowed: cv, load, pv)"),
    ({"log": {"file": "x.blf", "colour": 1}}, "log.colour: unknown key (allowed: bus, file)"),
    ({"log": {"file": "x.blf", "bus": True}}, "log.bus: true needs a can_io driver"),
    ({"setpoint": 20.0, "autotune": {"y_max": 10.0}}, "setpoint: must lie inside autotune's"),
    ({"pid": {"K": 1.0, "Ti": 1.0, "u_min": 1.0, "u_max": 0.0}}, "pid.u_max: must be > u_min"),
])
def test_session_keys_and_relations_name_the_key(tmp_path, override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        build_executor(session_config(tmp_path, handoff="none", **override))


def test_no_autotune_type_validates_its_own_keys():
    text = (ROOT / "docs" / "CONFIGURATION.md").read_text()
    heading = "## Types that validate their own keys"
    rest = text.split(heading, 1)[1] if heading in text else ""
    assert "autotune_session" not in rest and "`experiment`" not in rest
    for title in ("## program autotune_session\n", "## program autotune_session.log\n",
                  "## program autotune_session.units\n", "## program experiment\n",
                  "## program experiment.autotune\n"):
        assert title in text


def test_a_null_part_of_the_worker_result_is_left_out_and_said():
    record = SessionRecord(results={"new": {"models": None, "best": "fotd",
                                            "tuning": {"pi": {"K": 1.0, "Ti": 2.0}},
                                            "experiment": {"samples": 10}}})
    part = worker_part(record)
    assert part == {"experiment": {"samples": 10}}  # no models: neither best nor tuning
    assert record.notes == ["worker result: 'models' is a NoneType, not a dict; left out of "
                            "the report"]
    worker_part(record)
    assert len(record.notes) == 1  # said once


def test_a_transition_carries_its_note_and_skip():
    assert Next("best model sotd").skip is None
    assert Next("certain", skip=Step.IDENTIFY).skip is Step.IDENTIFY
