"""softplc audit: historian shapes, indices, verdicts, closed-loop identification, CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from identification.audit import indices as ix
from identification.audit.closed_loop import identify_closed_loop
from identification.audit.record import read_record
from identification.audit.simulate import ChoudhuryValve, LoopCase, make_case, simulate_loop
from identification.audit.verdict import audit_loop
from identification.errors import LogError
from identification.tuning import sensitivity_peak
from plc_runtime.apps.cli import main


def _write(path: Path, rec: dict[str, np.ndarray], header: str = "Time,TIC-204.PV,TIC-204.SP,"
           "TIC-204.OP", every: int = 1) -> Path:
    with open(path, "w") as fh:
        fh.write(header + "\n")
        for i in range(0, rec["t"].size, every):
            fh.write(f"{1.7e9 + rec['t'][i]:.0f},{rec['pv'][i]:.5f},{rec['sp'][i]:.5f},"
                     f"{rec['cv'][i]:.4f}\n")
    return path


# --- historian shapes -------------------------------------------------------------------------
def test_historian_export_with_preamble_units_trailer_us_dates_and_thousands(tmp_path):
    lines = ["Exported from PI DataLink", "Server: HIST01;Start: 01/02/2026", "",
             "Timestamp;TIC-204.OUT;TIC-204.SP;TIC-204.PV", ";%;degC;degC"]
    for k in range(30):
        sec = k % 60
        lines.append(f"01/02/2026 01:{k // 60:02d}:{sec:02d} PM;{40 + k % 3};1,200.5;"
                     f"1,2{k % 10}0.25")
    lines += ["End of data", "Rows: 30"]
    p = tmp_path / "export.csv"
    p.write_text("\n".join(lines) + "\n")
    rec = read_record(str(p))
    assert rec.t[0] == 0 and rec.t[-1] == 29
    assert rec.sp[0] == pytest.approx(1200.5)
    assert rec.pv[1] == pytest.approx(1210.25)
    assert rec.cv[2] == 42
    layout = rec.meta["layout"]
    assert layout["preamble_lines"] == 2 and layout["trailer_lines"] == 2
    assert layout["units_row"][1] == "%"
    assert rec.meta["columns"]["cv"] == "TIC-204.OUT"


def test_skip_rows_and_bad_row_named_by_line(tmp_path):
    p = tmp_path / "r.csv"
    body = "\n".join(f"{k},{50 + k % 2},50,{40 + k % 3}" for k in range(40))
    p.write_text("title line, with, commas, here, too\nt,pv,sp,cv\n" + body + "\n")
    rec = read_record(str(p), skip_rows=1)
    assert rec.t.size == 40 and rec.meta["layout"]["skipped_rows"] == 1
    p.write_text("t,pv,sp,cv\n" + body.replace("\n20,", "\n20.x,", 1) + "\n")
    with pytest.raises(LogError) as err:
        read_record(str(p))
    assert ":22: non-numeric" in str(err.value)


def test_minute_stamps_faster_than_their_resolution_are_refused(tmp_path):
    p = tmp_path / "m.csv"
    rows = [f"2026-01-02 10:{k // 2:02d},{50 + k % 2},50,40" for k in range(40)]
    p.write_text("Time,PV,SP,CV\n" + "\n".join(rows) + "\n")
    with pytest.raises(LogError, match="resolution of 60 s"):
        read_record(str(p))


def test_minute_record_too_coarse_for_the_loop_is_insufficient(tmp_path):
    case = make_case("ok", 3, duration=6 * 3600.0)
    rec = simulate_loop(case)
    p = _write(tmp_path / "coarse.csv", rec, every=60)
    r = read_record(str(p), time_unit="s")
    res = audit_loop(r.t, r.sp, r.pv, r.cv, K=case.K, Ti=case.Ti)
    if case.Ti < 180:
        assert res["verdict"] == "insufficient" and "too coarse" in res["reason"]


# --- indices ----------------------------------------------------------------------------------
def test_indices_on_known_signals():
    h = 1.0
    t = np.arange(20000) * h
    rng = np.random.default_rng(0)
    e = np.sin(2 * np.pi * t / 200) + 0.05 * rng.standard_normal(t.size)
    osc = ix.oscillation(e, h)
    assert osc["period"] == pytest.approx(200, rel=0.05)
    assert osc["regularity"] > 3 and osc["strength"] > 0.8 and osc["decay"] > 0.9
    assert ix.noise_sigma(rng.standard_normal(50000)) == pytest.approx(1.0, rel=0.03)
    white = rng.standard_normal(20000)
    assert ix.harris_index(white, 5) > 0.9
    cv = np.where(t % 1000 < 300, 100.0, 50.0)
    assert ix.saturation(cv, 0, 100, h)["share"] == pytest.approx(0.3, abs=0.01)
    even = ix.horch(np.cos(2 * np.pi * t / 200), -np.cos(2 * np.pi * t / 200), 200)
    odd = ix.horch(np.cos(2 * np.pi * t / 200), np.sin(2 * np.pi * t / 200), 200)
    assert even["oddness"] < 0.1 < 0.9 < odd["oddness"]
    square = np.sign(np.sin(2 * np.pi * t / 200))
    assert ix.shape(square, 0.01, 1)["nonsine"] > 0.9
    assert ix.shape(np.sin(2 * np.pi * t / 200), 0.01, 1)["nonsine"] < 0.1


def test_fit_pi_recovers_the_controller():
    case = make_case("ok", 11, duration=3600.0)
    rec = simulate_loop(case)
    e = rec["sp"] - rec["pv"]
    pi = ix.fit_pi(e, rec["cv"], 1.0, np.ones(e.size, bool))
    assert pi["K"] == pytest.approx(case.K, rel=1e-6)
    assert pi["Ti"] == pytest.approx(case.Ti, rel=1e-6)


def test_choudhury_valve_sticks_until_the_band_is_exceeded():
    v = ChoudhuryValve(S=4.0, J=1.0, x0=50.0)
    out = [v.step(50.0 + 0.5 * k) for k in range(12)]
    assert out[:8] == [50.0] * 8  # stuck until the CV has moved more than S
    assert out[9] == pytest.approx(54.5 - 1.5)  # then slips, lagging by (S - J)/2


# --- verdicts ---------------------------------------------------------------------------------
@pytest.mark.parametrize("label", ["saturated", "disturbance", "insufficient"])
def test_clear_faults_get_their_verdict(label):
    case = make_case(label, 21)
    rec = simulate_loop(case)
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    assert res["verdict"] == label, res["reason"]
    assert res["reason"]


def test_a_well_tuned_noisy_loop_with_load_steps_is_ok():
    num, den, L = (1.0 / 60,), (1.0, 1.0 / 60), 8.0
    from identification.audit.simulate import good_tuning
    from identification.models import Model

    K, Ti = good_tuning(Model(num, den, L))
    case = LoopCase("ok", num, den, L, K, Ti, noise=0.3,
                    load_steps=[(1800.0 * k, 4.0 * (-1) ** k) for k in range(1, 8)])
    rec = simulate_loop(case)
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"])
    assert res["verdict"] == "ok", res["reason"]
    assert res["suggested"] is None


def test_closed_loop_identification_through_the_known_pi():
    num, den, L = (2.0 / (80 * 20),), (1.0, 100 / 1600, 1 / 1600), 10.0
    K, Ti = 0.1, 200.0  # sluggish
    case = LoopCase("sluggish", num, den, L, K, Ti, noise=0.05,
                    sp_steps=[(1000.0, 5.0), (6000.0, -5.0)])
    rec = simulate_loop(case)
    cl = identify_closed_loop(rec["sp"], rec["pv"], rec["cv"], 1.0, K, Ti, 0.05)
    assert cl is not None and cl["best"] is not None
    assert cl["best"]["fit"] > 0.9
    gain = cl["best"]["num"][-1] / cl["best"]["den"][-1]
    assert gain == pytest.approx(2.0, rel=0.1)
    sug = cl["suggested"]
    assert sug["Ms_worst"] <= 1.5 + 1e-9
    assert sensitivity_peak(case.process(), sug["K"], sug["Ti"]) <= 1.6
    res = audit_loop(rec["t"], rec["sp"], rec["pv"], rec["cv"], K=K, Ti=Ti)
    assert res["verdict"] == "sluggish"
    assert res["suggested"]["action"].startswith("retune: K")


# --- the command ------------------------------------------------------------------------------
def _records(tmp_path: Path) -> list[str]:
    paths = []
    for label, seed in (("saturated", 21), ("disturbance", 21)):
        rec = simulate_loop(make_case(label, seed, duration=3 * 3600.0))
        paths.append(str(_write(tmp_path / f"{label}.csv", rec)))
    return paths


def test_cli_writes_json_ranking_page_and_trends(tmp_path, capsys):
    import jsonschema

    from identification.audit.report import schema

    logs = _records(tmp_path)
    out = tmp_path / "out"
    code = main(["audit", *logs, "--json", str(tmp_path / "a.json"), "--out", str(out),
                 "--jobs", "1"])
    assert code == 0
    doc = json.loads((tmp_path / "a.json").read_text())
    jsonschema.validate(doc, schema())
    assert [lp["verdict"] for lp in doc["loops"]] == ["saturated", "disturbance"]
    assert doc["summary"]["to_act_on"][0].endswith("saturated.csv")
    rows = list(csv.reader(open(out / "ranking.csv")))
    assert rows[0][:3] == ["rank", "file", "verdict"] and len(rows) == 3
    assert (out / "trends" / "saturated.png").stat().st_size > 1000
    assert "saturated.csv" in (out / "index.html").read_text()
    assert "1 disturbance" in capsys.readouterr().out


def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["audit", str(tmp_path / "missing.csv"), "--json", str(tmp_path / "a.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("softplc audit: error:")
    logs = _records(tmp_path)
    assert main(["audit", logs[0], "--json", str(tmp_path / "a.json"), "--K", "1"]) == 2
    assert "--K and --Ti go together" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t,pv,sp,cv\n1,2,3\n")
    assert main(["audit", logs[0], str(bad), "--json", str(tmp_path / "b.json"),
                 "--jobs", "1"]) == 2
    doc = json.loads((tmp_path / "b.json").read_text())
    assert doc["loops"][0]["verdict"] == "saturated" and doc["loops"][1]["verdict"] == "error"


def test_cli_on_a_dask_local_cluster_gives_the_same_verdicts(tmp_path):
    pytest.importorskip("distributed")
    logs = _records(tmp_path)
    assert main(["audit", *logs, "--json", str(tmp_path / "d.json"), "--dask", "local",
                 "--jobs", "1"]) == 0
    doc = json.loads((tmp_path / "d.json").read_text())
    assert [lp["verdict"] for lp in doc["loops"]] == ["saturated", "disturbance"]


def test_a_reader_that_closes_stdout_ends_the_command_quietly_with_141(tmp_path):
    import subprocess
    import sys

    logs = _records(tmp_path)
    p = subprocess.Popen([sys.executable, "-m", "plc_runtime", "audit", *logs, "--json",
                          str(tmp_path / "a.json"), "--jobs", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # as `| head -0` would
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err
