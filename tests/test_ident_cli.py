"""The replay CLI: table, JSON and figure; bad input gives exit code 2 and no result file."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from identification.cli import add_replay_arguments, format_table, replay_main
from identification.experiment import Experiment
from identification.readers.csv_log import write_csv
from identification.synthetic import relay_experiment

ROOT = Path(__file__).resolve().parents[1]
TRUE = ([0.1], [1.0, 0.7, 0.1], 1.5)


def _parse(argv):
    p = argparse.ArgumentParser()
    add_replay_arguments(p)
    return p.parse_args(argv)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("logs") / "exp.csv"
    write_csv(str(path), Experiment.from_dict(relay_experiment(*TRUE, h=0.1,
                                                               design="Rel2Ch0",
                                                               noise_sigma=0.002)))
    return path


def test_replay_writes_json_and_figure_and_prints_table(log, tmp_path, capsys):
    out, fig = tmp_path / "r.json", tmp_path / "r.png"
    rc = replay_main(_parse([str(log), "--models", "fotd,sotd", "--json", str(out), "--plot",
                             str(fig), "--true-num", "0.1", "--true-den", "1,0.7,0.1",
                             "--true-delay", "1.5"]))
    assert rc == 0
    res = json.loads(out.read_text())
    assert set(res["models"]) == {"fotd", "sotd"}
    m = res["models"]["sotd"]
    assert {"num", "den", "delay", "mse", "fit_percent", "nugap", "vinnicombe"} <= set(m)
    assert m["den"][0] == 1.0 and len(m["den"]) == 3  # descending powers of s
    assert m["nugap"] < 0.05
    assert res["best"] == "sotd" and res["tuning"]["model"] == "sotd"
    assert {"samples", "h", "duration", "noise_sigma"} <= set(res["experiment"])
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "sotd" in text and "nu-gap" in text and "amigo_pi" in text and "best model" in text


@pytest.mark.parametrize(("content", "message"), [
    ("", "empty file"),
    ("t,u\n0,1\n", "missing columns: y"),
    ("t,u,y\n" + "".join(f"{k},{1.0},{k}\n" for k in range(30)), "no excitation"),
])
def test_bad_log_exit_2_and_no_result_file(tmp_path, capsys, content, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    out = tmp_path / "r.json"
    assert replay_main(_parse([str(bad), "--json", str(out), "--plot",
                               str(tmp_path / "f.png")])) == 2
    err = capsys.readouterr().err
    assert message in err and str(bad) in err
    assert not out.exists() and not (tmp_path / "f.png").exists()


def test_bad_options(log, capsys):
    assert replay_main(_parse([str(log), "--true-num", "1"])) == 2
    assert "go together" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        _parse([str(log), "--models", "fotd,pid"])
    with pytest.raises(SystemExit):
        _parse([str(log), "--true-den", "1,x"])


def test_python_m_identification_subprocess(log, tmp_path):
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "identification", str(log), "--models", "sotd",
                        "--json", str(out)], cwd=ROOT, capture_output=True, text=True,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["best"] == "sotd"
    p = subprocess.run([sys.executable, "-m", "identification", str(tmp_path / "none.csv")],
                       cwd=ROOT, capture_output=True, text=True,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert p.returncode == 2 and "no such file" in p.stderr


def test_format_table_without_true_model():
    res = {"experiment": {"samples": 10, "h": 0.1, "duration": 0.9, "noise_sigma": None},
           "models": {"fotd": {"num": [1.0], "den": [1.0, 2.0], "delay": 0.5, "mse": 0.1,
                               "fit_percent": 90.0, "tunings": {}}},
           "best": "fotd",
           "tuning": {"pi": {"K": 1.0, "Ti": 2.0, "Td": 0.0, "b": 0.0, "Ms": 1.3},
                      "pid": {"K": 1.5, "Ti": 1.0, "Td": 0.2, "b": 0.0, "Ms": 1.4}}}
    text = format_table(res)
    assert "nu-gap" not in text and "n/a" in text and "Td=0.2" in text


@pytest.mark.parametrize(("content", "message"), [
    # u changes only at the last sample: it never acts on a measured y
    ("t,u,y\n" + "".join(f"{k},{1 if k == 29 else 0},{0.001 * (k % 2)}\n" for k in range(30)),
     "no excitation"),
    # y near the float range: refused before the fit as a damaged sample (a fit on such
    # values would run for minutes)
    ("t,u,y\n" + "".join(f"{k},{k % 3},{1e300 * k}\n" for k in range(30)),
     "implausible value 1e+300 in column y at sample 1"),
])
def test_numerically_hopeless_log_exit_2_and_no_result_file(tmp_path, capsys, content,
                                                             message):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    out = tmp_path / "r.json"
    assert replay_main(_parse([str(bad), "--models", "sotd", "--json", str(out)])) == 2
    err = capsys.readouterr().err
    assert message in err and str(bad) in err
    assert not out.exists()


def test_time_not_increasing_message_shows_plain_numbers(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,u,y\n" + "".join(f"{2 if k == 5 else k},{k % 3},{k}\n"
                                       for k in range(30)))
    assert replay_main(_parse([str(bad)])) == 2
    err = capsys.readouterr().err
    assert "time not increasing at sample 5 (t=2.0 after 4.0)" in err


@pytest.mark.parametrize(("extra", "message"), [
    (["--true-num", "1", "--true-den", "1,0.7,0.1", "--true-delay", "nan"], "--true-delay"),
    (["--true-num", "1", "--true-den", "1,0.7,0.1", "--true-delay", "-1"], "--true-delay"),
    (["--true-num", "1,2,3", "--true-den", "1,1"], "improper"),
    (["--true-num", "inf", "--true-den", "1,1"], "finite"),
    (["--json", "/nonexistent-dir/r.json"], "directory does not exist"),
])
def test_bad_option_values_exit_2(log, capsys, extra, message):
    assert replay_main(_parse([str(log), "--models", "fotd", *extra])) == 2
    assert message in capsys.readouterr().err


def test_cli_model_kinds_match_the_models_module():
    """The CLI keeps its own copy of the kinds (so parsing loads no numpy): the same tuple."""
    from identification.cli import KINDS
    from identification.models import KINDS as MODEL_KINDS

    assert KINDS == MODEL_KINDS


@pytest.mark.parametrize("bad", ["none.csv", "adir"])
def test_replay_reports_a_bad_path_before_importing_numpy_scipy_or_can(tmp_path, bad):
    """`softplc replay MISSING.csv` must answer at once: no heavy import before the check."""
    (tmp_path / "adir").mkdir()
    probe = ("import sys; from plc_runtime.apps.cli import main;"
             "rc = main(['replay', sys.argv[1]]);"
             "heavy = {m.split('.')[0] for m in sys.modules} & "
             "{'numpy', 'scipy', 'matplotlib', 'cantools', 'can'};"
             "print('HEAVY', sorted(heavy)); raise SystemExit(rc)")
    p = subprocess.run([sys.executable, "-c", probe, str(tmp_path / bad)],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2
    assert str(tmp_path / bad) in p.stderr and "softplc replay: error:" in p.stderr
    assert "HEAVY []" in p.stdout
