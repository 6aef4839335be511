"""Log readers and the bad-input rules: every problem is a LogError naming file and reason."""

from __future__ import annotations

import json

import numpy as np
import pytest

from identification.errors import LogError
from identification.experiment import Experiment, uniform, validate
from identification.readers import read_log, register_reader
from identification.readers.csv_log import write_csv


def _good(n: int = 50) -> Experiment:
    t = 0.1 * np.arange(n)
    u = np.where(t > 1.0, 1.0, 0.0)
    y = np.cumsum(u) * 0.01
    return Experiment(t, u, y, np.array(["NOISE"] * 10 + ["RELAY"] * (n - 10)),
                      extra={"yf": y * 0.5})


def _write(tmp_path, text: str, name: str = "log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_csv_roundtrip_keeps_phase_extra_and_sidecar_meta(tmp_path):
    exp = _good()
    path = tmp_path / "run1.csv"
    write_csv(str(path), exp)
    (tmp_path / "run1.meta.json").write_text(json.dumps({"h": 0.1, "noise_sigma": 0.02}))
    got = read_log(path)
    np.testing.assert_array_equal(got.t, exp.t)
    np.testing.assert_array_equal(got.u, exp.u)
    np.testing.assert_array_equal(got.y, exp.y)
    assert list(got.phase[:11]) == ["NOISE"] * 10 + ["RELAY"]
    np.testing.assert_array_equal(got.extra["yf"], exp.extra["yf"])
    # the sidecar's meta, plus what the importer found (columns, time unit, missing samples)
    assert {k: got.meta[k] for k in ("h", "noise_sigma")} == {"h": 0.1, "noise_sigma": 0.02}
    assert got.meta["import"]["columns"] == {"t": "t", "u": "u", "y": "y"}
    assert got.meta["missing_samples"] == 0
    assert got.source == str(path)


def test_sidecar_with_full_log_name_and_column_order_case(tmp_path):
    lines = ["# a comment", "Y,T,U"] + [f"{0.01 * k},{0.1 * k},{k % 7}" for k in range(30)]
    p = _write(tmp_path, "\n".join(lines) + "\n", "x.csv")
    (tmp_path / "x.csv.meta.json").write_text(json.dumps({"meta": {"design": "Rel2Ch0"}}))
    got = read_log(p)
    assert got.t[3] == pytest.approx(0.3) and got.u[3] == 3 and got.y[3] == pytest.approx(0.03)
    assert got.meta["design"] == "Rel2Ch0"


@pytest.mark.parametrize(("text", "reason", "line"), [
    ("", "empty file", None),
    ("t,u\n0,1\n", "missing columns: y", 1),
    ("t,u,y\n", "no samples", None),
    ("t,u,y\n0,0,0\n0.1,abc,0\n", "non-numeric value 'abc' in column u", 3),
    ("t,u,y\n0,0,0\n0.1,1,nan\n", "non-finite value 'nan' in column y", 3),
    ("t,u,y\n0,0,0\n0.1,1\n", "expected 3 fields, got 2", 3),
])
def test_bad_csv_names_problem_file_and_line(tmp_path, text, reason, line):
    p = _write(tmp_path, text)
    with pytest.raises(LogError) as ei:
        read_log(p)
    assert reason in str(ei.value)
    assert p in str(ei.value)
    assert ei.value.line == line


def _csv(rows):
    return "t,u,y\n" + "".join(f"{t!r},{u!r},{y!r}\n" for t, u, y in rows)


def test_time_not_increasing(tmp_path):
    rows = [(0.1 * k, float(k % 3), 0.01 * k) for k in range(30)]
    rows[12] = (rows[11][0], 1.0, 0.0)
    with pytest.raises(LogError, match="time not increasing at sample 12"):
        read_log(_write(tmp_path, _csv(rows)))


def test_too_few_samples_and_constant_u(tmp_path):
    with pytest.raises(LogError, match="too few samples: 5"):
        read_log(_write(tmp_path, _csv([(0.1 * k, float(k), 0.0) for k in range(5)]), "a.csv"))
    with pytest.raises(LogError, match="no excitation: u is constant"):
        read_log(_write(tmp_path, _csv([(0.1 * k, 2.0, 0.1 * k) for k in range(40)]), "b.csv"))


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "nope.csv")
    p = _write(tmp_path, "x", "log.xyz")
    with pytest.raises(LogError, match="unknown log format '.xyz'"):
        read_log(p)


def test_registry_dispatch_with_sniffing(tmp_path, monkeypatch):
    import identification.readers as readers

    monkeypatch.setattr(readers, "_READERS", {k: list(v) for k, v in readers._READERS.items()})
    calls = []

    def reader(path, **opts):
        calls.append(opts)
        return _good()

    register_reader(".fake1", reader)
    got = read_log(_write(tmp_path, "anything", "a.fake1"), dbc="x.dbc")
    assert calls == [{"dbc": "x.dbc"}] and got.samples == 50
    # a sniffing reader for .csv takes the files it recognises, the CSV reader the rest
    register_reader(".csv", reader, sniff=lambda p: open(p).readline().startswith("timestamp"))
    read_log(_write(tmp_path, "timestamp,arbitration_id\n", "can.csv"))
    assert len(calls) == 2
    plain = read_log(_write(tmp_path, _csv([(0.1 * k, float(k % 2), 0.0 + k) for k in range(30)]),
                            "plain.csv"))
    assert len(calls) == 2 and plain.samples == 30


def test_experiment_dict_validation():
    with pytest.raises(LogError, match="missing columns: y"):
        Experiment.from_dict({"t": [0, 1], "u": [0, 1]})
    exp = Experiment.from_dict({"t": [0, 1, 2], "u": [0, 1, 0], "y": [0, 0, 1], "yf": [0, 0, 1],
                                "models": ["sotd"], "meta": {"h": 1.0}})
    assert set(exp.extra) == {"yf"} and exp.meta == {"h": 1.0}
    with pytest.raises(LogError, match="too few samples"):
        validate(exp)


def test_uniform_resamples_jittered_time_with_zoh_u():
    t = np.array([0.0, 0.1, 0.21, 0.3, 0.4, 0.52, 0.6])
    exp = Experiment(t, np.arange(7.0), 2 * t)
    out, resampled = uniform(exp)
    assert resampled
    np.testing.assert_allclose(out.t, 0.1 * np.arange(7))
    np.testing.assert_array_equal(out.u, [0, 1, 1, 3, 4, 4, 6])  # held, not interpolated
    np.testing.assert_allclose(out.y, 2 * out.t)
    same, r2 = uniform(Experiment(0.1 * np.arange(7), np.arange(7.0), np.zeros(7)))
    assert not r2


def test_csv_reader_ignores_options_meant_for_can_logs(tmp_path):
    p = _write(tmp_path, _csv([(0.1 * k, float(k % 2), 0.5 * k) for k in range(25)]))
    assert read_log(p, dbc="softplc.dbc", allow_incomplete=True).samples == 25


def test_an_isolated_bad_sample_is_repaired_and_reported():
    """The sequencer holds a single NaN reading and lists it; the worker interpolates it
    (at most 1 % of the samples, never the first or last) and says so in the result."""
    import math

    import numpy as np

    from identification.experiment import Experiment, repair_isolated
    from identification.identify import identify

    t = np.arange(400) * 0.1
    u = np.where((t > 5) & (t < 20), 1.0, 0.0)
    y = np.zeros_like(t)
    for k in range(1, t.size):  # y' = -y + u, exact ZOH
        y[k] = y[k - 1] * math.exp(-0.1) + (1 - math.exp(-0.1)) * u[k - 1]
    y_bad = y.copy()
    y_bad[150] = np.nan
    fixed, idx = repair_isolated(Experiment(t, u, y_bad))
    assert idx == [150] and np.isfinite(fixed.y).all()
    assert fixed.y[150] == pytest.approx(0.5 * (y[149] + y[151]))
    res = identify({"t": t.tolist(), "u": u.tolist(), "y": [None if k == 150 else v
                                                           for k, v in enumerate(y)]},
                   models=("fotd",), with_bode=False)
    assert res["experiment"]["repaired_samples"] == [150]
    many = y.copy()
    many[100:110] = np.nan  # 2.5 %: not a glitch any more
    assert repair_isolated(Experiment(t, u, many))[1] == []
    # refused with a message that says how many and what would have been filled in
    from identification.errors import LogError

    with pytest.raises(LogError, match=r"sample 100 \(10 of 400 samples; up to 1% of y"):
        identify({"t": t.tolist(), "u": u.tolist(), "y": many.tolist()}, models=("fotd",),
                 with_bode=False)


def test_csv_with_utf8_bom_as_saved_by_spreadsheets(tmp_path):
    rows = [(0.1 * k, float(k % 3), 0.01 * k) for k in range(30)]
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + _csv(rows).encode())
    exp = read_log(p)
    assert exp.samples == 30 and exp.u[1] == 1.0


def test_phase_of_wrong_length_is_a_log_error():
    exp = Experiment.from_dict({"t": [0.1 * k for k in range(30)],
                                "u": [float(k % 3) for k in range(30)],
                                "y": [0.01 * k for k in range(30)], "phase": ["RELAY"] * 29})
    with pytest.raises(LogError, match="phase column has 29 entries for 30 samples"):
        validate(exp)
