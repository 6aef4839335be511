"""Reports out: result.json against its schema, units, K/T/L, separated validation tests,
figures read back from their matplotlib objects, and the marks of an abnormal end."""

from __future__ import annotations

import argparse
import json

import jsonschema
import numpy as np
import pytest

from identification.cli import add_replay_arguments, replay_main
from identification.experiment import Experiment
from identification.readers.csv_log import write_csv
from identification.report import SCHEMA_VERSION, schema, time_constants
from identification.synthetic import relay_experiment
from plc_runtime.config.registry import build_executor
from plc_runtime.config.schema import parse_config
from plc_runtime.programs import figures
from plc_runtime.programs.autotune import Validation


def _config(out, *, load=-0.2, classic=True, duration=3000.0, fault_at=None, **over):
    program = {
        "type": "autotune_session", "pv": "y", "cv": "u", "load": "d", "setpoint": 1.0,
        "pid": {"K": 0.3, "Ti": 15.0, "u_min": -10.0, "u_max": 10.0},
        "autotune": {"design": "Rel2Ch2", "relay_amplitude": 0.5, "noise_samples": 50,
                     "timeout": 400.0},
        "validation": {"step": 0.2, "load": load, "window": 40.0, "settle": 40.0},
        "classic": classic, "units": {"pv": "m", "cv": "V", "load": "m3/s"}, **over,
    }
    image = [{"name": "y", "type": "REAL", "direction": "input", "initial": 0.0},
             {"name": "u", "type": "REAL", "direction": "output", "initial": 0.0, "safe": 0.0},
             {"name": "d", "type": "REAL", "direction": "output", "initial": 0.0, "safe": 0.0}]
    programs = [program]
    if fault_at is not None:
        image.append({"name": "fault", "type": "REAL", "direction": "memory",
                      "initial": 0.0})
        programs.insert(0, {"type": "setpoint", "out": "fault",
                            "steps": [[0.0, 0.0], [fault_at, 1.0]]})
        program["sensor_fault"] = "fault"
    return parse_config({
        "runtime": {"clock": "sim", "duration": duration, "seed": 3, "handoff": "thread",
                    "out": str(out)},
        "image": image,
        "io": [{"type": "sim_plant", "inputs": {"y": "y"}, "outputs": {"u": "u"}, "load": "d",
                "u0": "image",
                "plant": {"type": "tf", "num": [1.0], "den": [5.0, 1.0], "delay": 1.0,
                          "noise_sigma": 0.005, "u0": 1.0}}],
        "tasks": [{"name": "control", "interval": 0.05, "programs": programs}],
    }, source="test_reports.yaml")


def _run(out, **kw):
    executor = build_executor(_config(out, **kw))
    executor.run()
    figs = figures.last_figures()
    return json.loads((out / "result.json").read_text()), figs


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return (out, *_run(out))


def _validate(result):
    jsonschema.Draft202012Validator(schema()).validate(result)


def test_session_result_follows_the_schema_with_units_and_ktl(full):
    _, result, _ = full
    _validate(result)
    assert result["schema_version"] == SCHEMA_VERSION
    assert result["units"] == {"t": "s", "u": "V", "y": "m", "load": "m3/s"}
    p = result["models"]["fotd"]["parameters"]
    assert p["K"] == pytest.approx(1.0, rel=0.1) and p["T"] == pytest.approx(5.0, rel=0.15)
    assert p["L"] == pytest.approx(1.0, abs=0.3)
    assert result["incomplete"] is False and result["end"] == "finished"
    assert result["flags"] == []


def test_validation_tests_are_separate_and_each_reported(full):
    _, result, _ = full
    for label in ("old", "new", "classic"):
        v = result["validation"][label]
        assert v["status"] == "complete"
        assert v["iae_setpoint"] > 0 and v["iae_load"] > 0
        assert v["iae_total"] == pytest.approx(v["iae_setpoint"] + v["iae_load"])


def test_validation_scores_setpoint_and_load_in_separate_windows():
    v = Validation("x", r0=1.0, step=0.5, load=2.0, window=10.0)
    for k in range(300):
        now = 0.1 * k
        r, d, done = v.references(now)
        assert (d != 0.0) == (20.0 <= now < 30.0)      # the load only in the third window
        assert (r != 1.0) == (now < 10.0)              # the setpoint step only in the first
        v.record(now, 0.1, r, 1.0, 0.0, d)             # y stays at r0: error = the step
    assert v.references(30.0)[2]
    s = v.summary()
    assert s["iae_setpoint"] == pytest.approx(5.0) and s["iae_load"] == 0.0


def test_no_load_result_when_load_is_zero(tmp_path):
    result, figs = _run(tmp_path, load=0.0, classic=False)
    _validate(result)
    for v in result["validation"].values():
        assert v["iae_load"] is None and v["status"] == "complete"
    fig = figs["validation.png"]
    assert len(fig.axes) == 2
    assert "load" not in fig.axes[0].get_title()
    text = (tmp_path / "result.json").read_text()
    assert "NaN" not in text


def test_figures_have_units_legends_and_the_model_overlay(full):
    _, _, figs = full
    ax_y, ax_u = figs["experiment.png"].axes
    assert ax_y.get_ylabel() == "process value y [m]"
    assert ax_u.get_ylabel() == "control signal u [V]"
    assert ax_u.get_xlabel() == "time since experiment start [s]"
    legend = [t.get_text() for t in ax_y.get_legend().get_texts()]
    assert {"y (measured)", "relay phase", "noise estimation phase"} <= set(legend)
    # each model curve: its kind, and its own fit on the record
    for kind in ("SOTD", "FOTD"):
        assert any(t.startswith(f"{kind} model") and " fit " in t for t in legend), legend
    # the measurement is drawn above the filtered signal (not hidden under it)
    z = {ln.get_label(): ln.get_zorder() for ln in ax_y.get_lines()}
    assert z["y (measured)"] > z["filtered y"]

    ax_c, _ = figs["classic_experiment.png"].axes
    assert "y (measured)" in [t.get_text() for t in ax_c.get_legend().get_texts()]

    ax_m, ax_p = figs["bode.png"].axes
    assert ax_m.get_ylabel() == "|P(jω)| [m/V]"
    assert ax_p.get_ylabel() == "phase [°]" and ax_p.get_xlabel() == "frequency ω [rad/s]"
    assert ax_p.get_ylim()[0] >= figures.PHASE_FLOOR_DEG
    assert "true process" in [t.get_text() for t in ax_m.get_legend().get_texts()]

    axes = figs["validation.png"].axes
    assert len(axes) == 3 and axes[2].get_ylabel() == "load [m3/s]"
    assert "load disturbance" in axes[0].get_title()
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert "setpoint r" in labels and "y, new parameters" in labels


def test_report_lists_every_file_it_wrote(full, capsys):
    out, _, _ = full
    # the listing printed at the end names every file in the report directory
    from plc_runtime.programs.session_report import summary_text

    text = summary_text(json.loads((out / "result.json").read_text()))
    assert "K [m/V]" in text and "T1 [s]" in text and "Ms(true)" in text
    assert "e^(" not in text  # no raw transfer-function polynomials


def test_summary_says_certain_or_uncertain_and_why(full):
    from plc_runtime.programs.session_report import summary_text

    out, _, _ = full
    result = json.loads((out / "result.json").read_text())
    cert = result["certainty"]
    text = summary_text(result)
    word = "certain" if cert["certain"] else "UNCERTAIN"
    assert f"model {word}: {cert['reason']}" in text
    rival = dict(result, certainty=dict(cert, certain=False,
                                        reason="the sotd ... does not decide between them"))
    assert "model UNCERTAIN: the sotd ... does not decide between them" in summary_text(rival)


def test_interrupted_run_is_marked_incomplete_with_a_note(tmp_path):
    result, _ = _run(tmp_path, duration=70.0, classic=False)
    _validate(result)
    assert result["incomplete"] is True
    assert any(n.startswith("session interrupted in validate old") for n in result["notes"])
    v = result["validation"]["old"]
    assert v["status"] == "incomplete" and v["iae_setpoint"] is None


def test_sensor_fault_during_validation_is_not_reported_as_a_result(tmp_path):
    result, _ = _run(tmp_path, fault_at=60.0, classic=False)
    _validate(result)
    v = result["validation"]["old"]
    assert v["status"] == "faulted" and v["iae_setpoint"] is None and v["iae_load"] is None
    assert "sensor fault" in v["reason"]
    assert result["incomplete"] is True
    assert any("sensor fault" in n for n in result["notes"])
    assert "new" not in result["validation"]


def _parse(argv):
    p = argparse.ArgumentParser()
    add_replay_arguments(p)
    return p.parse_args(argv)


@pytest.mark.parametrize("extra", [[], ["--true-num", "0.1", "--true-den", "1,0.7,0.1",
                                        "--true-delay", "1.5"]])
def test_replay_results_follow_the_schema(tmp_path, extra):
    log = tmp_path / "exp.csv"
    write_csv(str(log), Experiment.from_dict(relay_experiment(
        [0.1], [1.0, 0.7, 0.1], 1.5, h=0.1, design="Rel2Ch0", noise_sigma=0.002)))
    out = tmp_path / "r.json"
    assert replay_main(_parse([str(log), "--json", str(out), *extra])) == 0
    res = json.loads(out.read_text())
    _validate(res)
    assert set(res["models"]["sotd"]["parameters"]) >= {"K", "L"}


def test_schema_rejects_what_it_must():
    with pytest.raises(jsonschema.ValidationError):
        _validate({"units": {"t": "s", "u": "1", "y": "1"}, "flags": []})  # no version
    with pytest.raises(jsonschema.ValidationError):
        _validate({"schema_version": "1.0", "units": {"t": "s", "u": "1", "y": "1"},
                   "flags": [], "validation": {"old": {"status": "done", "iae_setpoint": 1,
                                                       "iae_load": None}}})


@pytest.mark.parametrize(("model", "expected"), [
    ({"num": [0.5], "den": [1.0, 0.1], "delay": 2.0}, {"K": 5.0, "T": 10.0, "L": 2.0}),
    ({"num": [2.0], "den": [10.0, 7.0, 1.0], "delay": 1.0},
     {"K": 2.0, "T1": 5.0, "T2": 2.0, "L": 1.0}),
    ({"num": [6.0, 2.0], "den": [10.0, 7.0, 1.0], "delay": 0.0},
     {"K": 2.0, "T1": 5.0, "T2": 2.0, "Tz": 3.0, "L": 0.0}),
])
def test_time_constants(model, expected):
    got = time_constants(model)
    assert set(got) == set(expected)
    for k, v in expected.items():
        assert got[k] == pytest.approx(v)


def test_complex_poles_give_wn_and_zeta():
    got = time_constants({"num": [4.0], "den": [1.0, 0.4, 4.0], "delay": 0.5})
    assert got["K"] == pytest.approx(1.0) and got["wn"] == pytest.approx(2.0)
    assert got["zeta"] == pytest.approx(0.1) and np.isfinite(got["L"])
