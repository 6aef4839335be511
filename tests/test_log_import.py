"""The log importer on real-looking historian / PLC trend exports, and the bad-log rules.

Every export below holds the same experiment as the clean ``t,u,y`` CSV: it must read back
to the same samples and identify to the same models. Each damaged log gets exit 2 with its
reason (or, on request, a reported segment / a flagged result).
"""

from __future__ import annotations

import argparse
import datetime
import json

import numpy as np
import pytest

from identification.cli import add_replay_arguments, replay_main
from identification.errors import LogError
from identification.experiment import Experiment
from identification.identify import identify
from identification.readers import csv_log, read_log
from identification.readers.csv_log import write_csv
from identification.synthetic import relay_experiment

T0 = datetime.datetime(2024, 5, 17, 8, 30)


@pytest.fixture(scope="module")
def clean() -> Experiment:
    d = relay_experiment([0.1], [1.0, 0.7, 0.1], 1.5, h=0.1, design="Rel2Ch0",
                         noise_sigma=0.002)
    e = Experiment.from_dict(d)
    return Experiment(e.t, e.u, e.y)


def _rows(e: Experiment):
    return [(float(e.t[k]), float(e.u[k]), float(e.y[k])) for k in range(e.t.size)]


def _iso(t: float) -> str:
    return (T0 + datetime.timedelta(seconds=t)).isoformat(timespec="milliseconds")


# name -> (file text builder, reader options)
EXPORTS = {
    "semicolon_decimal_comma_units": (
        lambda e: "Time [s];CV [%];PV [°C]\n" + "".join(
            f"{t!r};{u!r};{y!r}\n".replace(".", ",") for t, u, y in _rows(e)), {}),
    "tab_pv_cv": (
        lambda e: "time\tcv\tpv\n" + "".join(f"{t!r}\t{u!r}\t{y!r}\n" for t, u, y in _rows(e)),
        {}),
    "iso_timestamps_tags_status": (
        lambda e: "Timestamp,TIC101.OP,TIC101.PV,Status\n" + "".join(
            f"{_iso(t)},{u!r},{y!r},Good\n" for t, u, y in _rows(e)), {}),
    "epoch_ms_unit_in_header": (
        lambda e: "t [ms],u,y\n" + "".join(
            f"{1715934600000 + round(1000 * t)},{u!r},{y!r}\n" for t, u, y in _rows(e)), {}),
    "german_dates_pipe": (
        lambda e: "Zeit|Stellgrad|Istwert\n" + "".join(
            f"{(T0 + datetime.timedelta(seconds=t)).strftime('%d.%m.%Y %H:%M:%S.%f')[:-3]}"
            f"|{u!r}|{y!r}\n" for t, u, y in _rows(e)),
        {"u": "Stellgrad", "y": "3"}),
    "parenthesised_units_extra_columns": (
        lambda e: "# exported by a trend tool\nsetpoint,t (s),y (m),u (V),alarm\n" + "".join(
            f"0.5,{t!r},{y!r},{u!r},OK\n" for t, u, y in _rows(e)), {}),
    "minutes": (
        lambda e: "t [min],u,y\n" + "".join(f"{t / 60!r},{u!r},{y!r}\n" for t, u, y in _rows(e)),
        {}),
}


@pytest.mark.parametrize("name", sorted(EXPORTS))
def test_each_export_reads_back_to_the_clean_samples(tmp_path, clean, name):
    build, options = EXPORTS[name]
    p = tmp_path / f"{name}.csv"
    p.write_text(build(clean), encoding="latin-1" if name.startswith("german") else "utf-8")
    got = read_log(p, **options)
    np.testing.assert_allclose(got.t, clean.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.u, clean.u)
    np.testing.assert_array_equal(got.y, clean.y)


@pytest.mark.parametrize("name", ["semicolon_decimal_comma_units", "iso_timestamps_tags_status"])
def test_exports_identify_to_the_same_models_as_the_clean_csv(tmp_path, clean, name):
    ref_path = tmp_path / "clean.csv"
    write_csv(str(ref_path), clean)
    ref = identify(read_log(ref_path), models=("sotd",), with_bode=False)["models"]["sotd"]
    build, options = EXPORTS[name]
    p = tmp_path / f"{name}.csv"
    p.write_text(build(clean))
    got = identify(read_log(p, **options), models=("sotd",), with_bode=False)["models"]["sotd"]
    np.testing.assert_allclose(got["den"], ref["den"], rtol=1e-6)
    np.testing.assert_allclose(got["num"], ref["num"], rtol=1e-6)
    assert got["delay"] == pytest.approx(ref["delay"], rel=1e-6)


def test_units_from_the_header_reach_the_result(tmp_path, clean):
    p = tmp_path / "u.csv"
    p.write_text(EXPORTS["semicolon_decimal_comma_units"][0](clean))
    exp = read_log(p)
    assert exp.meta["import"]["units"] == {"u": "%", "y": "°C"}
    assert exp.meta["import"]["csv"] == {"separator": ";", "decimal": ","}


def _parse(argv):
    p = argparse.ArgumentParser()
    add_replay_arguments(p)
    return p.parse_args(argv)


def _replay(tmp_path, e: Experiment | str, *extra: str) -> tuple[int, str, str, dict | None]:
    if isinstance(e, Experiment):
        p = tmp_path / "log.csv"
        write_csv(str(p), e)
    else:
        p = tmp_path / "log.csv"
        p.write_text(e)
    out = tmp_path / "r.json"
    rc = replay_main(_parse([str(p), "--models", "fotd,sotd", "--no-bode", "--json", str(out),
                             *extra]))
    return rc, str(p), out.read_text() if out.exists() else "", (
        json.loads(out.read_text()) if out.exists() else None)


def test_a_gap_is_refused_with_its_position(tmp_path, clean, capsys):
    t = clean.t.copy()
    t[150:] += 10_000.0
    rc, path, _, res = _replay(tmp_path, Experiment(t, clean.u, clean.y))
    err = capsys.readouterr().err
    assert rc == 2 and res is None
    assert f"{path}: gap in the log at sample 150" in err and "--longest-segment" in err


def test_longest_segment_is_used_and_reported(tmp_path, clean, capsys):
    t = clean.t.copy()
    t[200:] += 10_000.0
    rc, _, _, res = _replay(tmp_path, Experiment(t, clean.u, clean.y), "--longest-segment")
    assert rc == 0
    seg = res["experiment"]["segment"]
    assert (seg["start_sample"], seg["stop_sample"], seg["of_samples"]) == (0, 200, t.size)
    assert res["experiment"]["samples"] == 200
    assert "segment: samples 0..199" in capsys.readouterr().out


def test_a_late_last_time_stamp_is_a_gap_not_a_tuning(tmp_path, clean, capsys):
    t = clean.t.copy()
    t[-1] = 10_000.0  # would give K = 183.6 with only "resampled": true
    rc, _, _, res = _replay(tmp_path, Experiment(t, clean.u, clean.y))
    assert rc == 2 and res is None
    assert f"gap in the log at sample {t.size - 1}" in capsys.readouterr().err


def test_time_in_milliseconds_without_unit_is_refused_then_accepted_with_the_unit(
        tmp_path, clean, capsys):
    text = "t,u,y\n" + "".join(f"{round(1000 * t)},{u!r},{y!r}\n" for t, u, y in _rows(clean))
    rc, _, _, _ = _replay(tmp_path, text)
    assert rc == 2
    assert "milliseconds? give --time-unit ms" in capsys.readouterr().err
    rc, _, _, res = _replay(tmp_path, text, "--time-unit", "ms")
    assert rc == 0 and res["experiment"]["h"] == pytest.approx(0.1)


def test_negative_gain_result_is_refused_with_the_reason(tmp_path, clean, capsys):
    flipped = Experiment(clean.t, clean.u, -clean.y)
    rc, _, _, res = _replay(tmp_path, flipped)
    err = capsys.readouterr().err
    assert rc == 2 and res is None
    assert "result refused" in err and "wrong sign for a direct-acting loop" in err
    # kept on request, flags in the file
    rc, _, _, res = _replay(tmp_path, flipped, "--accept-flagged")
    assert rc == 0
    assert {"pi_wrong_sign", "model_gain_sign"} <= {f["code"] for f in res["flags"]}
    # a reverse-acting loop: the negative gain is right
    rc, _, _, res = _replay(tmp_path, flipped, "--direction", "reverse")
    assert rc == 0 and res["flags"] == [] and res["tuning"]["pi"]["K"] < 0


def test_poor_fit_is_flagged(tmp_path, capsys):
    rng = np.random.default_rng(3)
    n = 400
    t = 0.1 * np.arange(n)
    u = np.where((np.arange(n) // 50) % 2 == 0, 1.0, -1.0)
    y = 0.02 * np.convolve(u, np.ones(20) / 20, mode="same") + rng.normal(0, 0.2, n)
    rc, _, _, res = _replay(tmp_path, Experiment(t, u, y), "--accept-flagged")
    assert rc == 0
    assert "poor_fit" in {f["code"] for f in res["flags"]}
    assert "flag: poor_fit" in capsys.readouterr().out


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda t, u, y: (t, np.where(np.arange(t.size) == 77, 3.4e38, u), y),
     "implausible value 3.4e+38 in column u at sample 77"),
    (lambda t, u, y: (t * 1e-300, u, y), "implausible sampling interval"),
    (lambda t, u, y: (np.where(np.arange(t.size) == 50, 1e8, t), u, y),
     "time not increasing at sample 51"),
])
def test_damaged_logs_exit_2_with_the_reason(tmp_path, clean, capsys, mutate, message):
    t, u, y = mutate(clean.t.copy(), clean.u.copy(), clean.y.copy())
    rc, _, _, res = _replay(tmp_path, Experiment(t, u, y))
    assert rc == 2 and res is None
    assert message in capsys.readouterr().err


def test_a_directory_as_log_says_so(tmp_path, capsys):
    assert replay_main(_parse([str(tmp_path)])) == 2
    assert "is a directory, not a log file" in capsys.readouterr().err


def test_wrong_separator_guess_names_the_separator(tmp_path, capsys):
    p = tmp_path / "x.csv"
    p.write_text("t u y\n0 1 2\n")
    assert replay_main(_parse([str(p)])) == 2
    err = capsys.readouterr().err
    assert "missing columns" in err and "separator" in err and "--sep" in err


def test_ambiguous_and_mapped_columns(tmp_path, clean):
    rows = _rows(clean)
    p = tmp_path / "two_pv.csv"
    p.write_text("t,u,TIC1.PV,TIC2.PV\n" + "".join(f"{t!r},{u!r},{y!r},0.5\n"
                                                    for t, u, y in rows))
    with pytest.raises(LogError, match="ambiguous y column: 'TIC1.PV', 'TIC2.PV'"):
        read_log(p)
    got = read_log(p, y="tic1.pv")
    np.testing.assert_array_equal(got.y, clean.y)
    with pytest.raises(LogError, match="--y 'nope': no such column"):
        read_log(p, y="nope")


def test_too_many_rows_is_refused_before_parsing_it_all(tmp_path, monkeypatch):
    monkeypatch.setattr(csv_log, "MAX_SAMPLES", 100)
    p = tmp_path / "big.csv"
    p.write_text("t,u,y\n" + "".join(f"{k},{k % 2},{k}\n" for k in range(1000)))
    with pytest.raises(LogError, match="too many samples: more than 100"):
        read_log(p)


def test_binary_file_with_csv_name_is_a_log_error(tmp_path):
    p = tmp_path / "b.csv"
    p.write_bytes(b"\x00\x01\x02binary" * 10)
    with pytest.raises(LogError, match="not a text file"):
        read_log(p)


def test_worker_prints_one_line_per_job(tmp_path, clean, capsys):
    from identification.cli import add_worker_arguments, worker_main

    spool = tmp_path / "spool"
    (spool / "in").mkdir(parents=True)
    payload = {"t": clean.t.tolist(), "u": clean.u.tolist(), "y": clean.y.tolist(),
               "models": ["fotd"]}
    (spool / "in" / "job1.json").write_text(json.dumps({"id": "job1", "payload": payload}))
    (spool / "in" / "job2.json").write_text(json.dumps({"id": "job2", "payload": {"t": [0]}}))
    p = argparse.ArgumentParser()
    add_worker_arguments(p)
    assert worker_main(p.parse_args(["--spool", str(spool), "--once"])) == 0
    out = capsys.readouterr().out
    assert "worker: job job1: ok, best model fotd" in out
    assert "worker: job job2: error:" in out


def test_a_field_beyond_the_csv_limit_is_a_clear_refusal(tmp_path):
    """A line the csv module cannot split (a field over its 128 KiB limit) is the log's
    error, named, never a traceback."""
    from identification.errors import LogError
    from identification.readers import read_log

    path = tmp_path / "big.csv"
    rows = "".join(f"{i * 0.1},{i % 2},{i * 0.01}\n" for i in range(300))
    path.write_text("t,u,y\n" + "x" * 200_000 + ",1,2\n" + rows)
    with pytest.raises(LogError, match="field larger than field limit"):
        read_log(str(path))
