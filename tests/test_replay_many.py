"""``softplc replay LOG... --out DIR [--dask ADDRESS|local]``: many logs, one result each,
a summary table; a failing log is reported and never loses the others."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from identification.experiment import Experiment
from identification.readers.csv_log import write_csv
from identification.synthetic import relay_experiment
from plc_runtime.apps.cli import main

PROCESSES = {"loop1": ([0.1], [1.0, 0.7, 0.1], 1.5), "loop2": ([1.0], [4.0, 1.0], 0.5)}
FAST = ["--models", "fotd,sotd", "--no-bode"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[str]:
    """Two loops' logs with the same file name (as two sessions write them) and a bad one."""
    root = tmp_path_factory.mktemp("plant")
    paths = []
    for loop, true in PROCESSES.items():
        (root / loop).mkdir()
        path = root / loop / "experiment.csv"
        write_csv(str(path), Experiment.from_dict(relay_experiment(
            *true, h=0.1, design="Rel2Ch0", noise_sigma=0.002)))
        paths.append(str(path))
    bad = root / "loop3.csv"
    bad.write_text("t,u,y\n" + "".join(f"{k},1.0,{k}\n" for k in range(30)))  # no excitation
    return [*paths, str(bad)]


def _check_outputs(out: Path, logs: list[str], single: dict[str, dict]) -> None:
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["logs"]
    assert [r["log"] for r in rows] == logs
    assert [r["status"] for r in rows] == ["ok", "ok", "error"]
    assert [r["result"] for r in rows] == ["loop1-experiment.json", "loop2-experiment.json",
                                           None]
    assert rows[2]["error"].startswith(logs[2]) and "no excitation" in rows[2]["error"]
    assert not (out / "loop3.json").exists()
    for row in rows[:2]:
        res = json.loads((out / row["result"]).read_text())
        ref = single[row["log"]]  # the single-log replay's --json of the same log
        assert res["schema_version"] == ref["schema_version"] and res["flags"] == ref["flags"]
        assert res["best"] == ref["best"] == row["best"]
        for kind, model in ref["models"].items():
            assert res["models"][kind]["num"] == pytest.approx(model["num"], rel=1e-6)
            assert res["models"][kind]["den"] == pytest.approx(model["den"], rel=1e-6)
            assert res["models"][kind]["delay"] == pytest.approx(model["delay"], rel=1e-6)
        assert res["tuning"]["pi"]["K"] == pytest.approx(row["pi_K"])
        assert res["experiment"]["source"] == row["log"]


@pytest.fixture(scope="module")
def single(logs, tmp_path_factory) -> dict[str, dict]:
    out = tmp_path_factory.mktemp("single")
    refs = {}
    for k, log in enumerate(logs[:2]):
        path = out / f"{k}.json"
        assert main(["replay", log, *FAST, "--json", str(path)]) == 0
        refs[log] = json.loads(path.read_text())
    return refs


def test_replay_of_many_logs_on_a_dask_local_cluster(logs, single, tmp_path, capsys):
    """``--dask ADDRESS`` with the address of a LocalCluster on 127.0.0.1 (worker processes:
    the logs travel as bytes, the results come back as JSON-safe dicts)."""
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "results"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        rc = main(["replay", *logs, *FAST, "--out", str(out), "--dask",
                   cluster.scheduler_address])
    captured = capsys.readouterr()
    assert rc == 2  # one log failed; the two others are written all the same
    _check_outputs(out, logs, single)
    assert "2 of 3 log(s) identified" in captured.out
    assert f"softplc replay: error: {logs[2]}: " in captured.err


def test_replay_of_many_logs_on_the_local_pool(logs, single, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["replay", *logs[:2], *FAST, "--out", str(out), "--jobs", "2"]) == 0
    rows = json.loads((out / "summary.json").read_text())["logs"]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for row in rows:
        res = json.loads((out / row["result"]).read_text())
        assert res["best"] == single[row["log"]]["best"]
        assert res["tuning"]["pi"]["K"] == pytest.approx(single[row["log"]]["tuning"]["pi"]["K"])
    assert "2 of 2 log(s) identified" in capsys.readouterr().out


@pytest.mark.parametrize(("extra", "message"), [
    ([], "several logs need --out DIR"),
    (["--out", "X", "--json", "r.json"], "--json takes one log"),
    (["--out", "X", "--plot", "r.png"], "--plot takes one log"),
    (["--out", "X", "--jobs", "0"], "--jobs must be >= 1"),
])
def test_many_log_option_errors(logs, tmp_path, capsys, extra, message):
    extra = [str(tmp_path / e) if e in ("X", "r.json", "r.png") else e for e in extra]
    assert main(["replay", *logs[:2], *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("softplc replay: error: ") and message in err


def test_a_missing_log_is_reported_before_anything_starts(logs, tmp_path, capsys):
    missing = str(tmp_path / "nope.csv")
    assert main(["replay", logs[0], missing, "--out", str(tmp_path / "o"),
                 "--dask", "tcp://127.0.0.1:1"]) == 2
    assert f"softplc replay: error: {missing}: no such file" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_an_unreachable_scheduler_is_a_clear_error():
    pytest.importorskip("distributed")
    from identification.cluster import DaskUnavailable, dask_executor

    with pytest.raises(DaskUnavailable, match="cannot connect to 'tcp://127.0.0.1:1'"):
        with dask_executor("tcp://127.0.0.1:1", timeout=1.0):
            pass


def test_a_lost_job_never_loses_the_others():
    from identification.worker import map_jobs

    def job(x: int) -> dict:
        if x == 2:
            raise MemoryError("worker killed")  # what a lost worker looks like to the client
        return {"ok": True, "result": x}

    with ThreadPoolExecutor(2) as ex:
        out = map_jobs(job, [1, 2, 3], ex)
    assert [r["ok"] for r in out] == [True, False, True]
    assert out[1]["error"] == "MemoryError: worker killed" and out[2]["result"] == 3
