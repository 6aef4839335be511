"""run_job, identify_many on several executors (dask optional), the spool service."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from identification.experiment import Experiment
from identification.readers.csv_log import write_csv
from identification.synthetic import relay_experiment
from identification.worker import (
    SpoolWorker,
    identify_many,
    run_job,
    safe_job,
    submit_job,
    wait_result,
)

ROOT = Path(__file__).resolve().parents[1]
TRUE = ([0.1], [1.0, 0.7, 0.1], 1.5)


def _exp(design="Rel2Ch0", **kw):
    return relay_experiment(*TRUE, h=0.1, design=design, **kw)


def test_run_job_with_experiment_dict_models_and_true_model():
    payload = dict(_exp())
    payload["models"] = ["sotd"]
    payload["true_model"] = [list(TRUE[0]), list(TRUE[1]), TRUE[2]]
    res = run_job(payload)
    assert list(res["models"]) == ["sotd"]
    assert res["models"]["sotd"]["nugap"] < 1e-3
    assert res["best"] == "sotd"


def test_run_job_with_log_path(tmp_path):
    p = tmp_path / "exp.csv"
    write_csv(str(p), Experiment.from_dict(_exp()))
    res = run_job(str(p))
    assert res["experiment"]["source"] == str(p)
    assert set(res["models"]) == {"fotd", "sotd", "soztd", "toztd"}


def test_safe_job_turns_bad_input_into_ok_false(tmp_path):
    bad = safe_job({"t": [0, 1, 2], "u": [0, 1, 0]})
    assert bad["ok"] is False and "missing columns: y" in bad["error"]
    assert safe_job(str(tmp_path / "missing.csv"))["ok"] is False
    assert "unknown models" in safe_job({**_exp(), "models": ["pid"]})["error"]
    assert "payload must be" in safe_job(42)["error"]


def _jobs():
    return [_exp(seed=1), _exp(seed=2, noise_sigma=0.001), {"t": [0.0], "u": [1], "y": [0]}]


def _check(results):
    assert [r["ok"] for r in results] == [True, True, False]
    assert "too few samples" in results[2]["error"]
    assert results[0]["result"]["models"]["sotd"]["mse"] < 1e-12


def test_identify_many_thread_pool_and_default_process_pool():
    with ThreadPoolExecutor(2) as ex:
        _check(identify_many(_jobs(), executor=ex, models=("sotd",)))
    _check(identify_many(_jobs(), models=("sotd",)))


def test_identify_many_on_a_dask_local_cluster():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        _check(identify_many(_jobs(), executor=client, models=("sotd",)))
        _check(identify_many(_jobs(), executor=client.get_executor(), models=("sotd",)))


def test_spool_once_good_bad_and_malformed_jobs(tmp_path):
    spool = tmp_path / "spool"
    submit_job(spool, "job-a", {**_exp(), "models": ["sotd"]})
    submit_job(spool, "job-b", {"t": [0, 1], "u": [0, 0], "y": [0, 1]})
    (spool / "in" / "job-c.json").write_text("{not json")
    (spool / "in" / ".job-d.json.tmp").write_text("{}")  # half-written: never a job
    w = SpoolWorker(spool)
    assert w.run(once=True) == 3
    out = {p.stem: json.loads(p.read_text()) for p in (spool / "out").glob("*.json")}
    assert set(out) == {"job-a", "job-b", "job-c"}
    assert out["job-a"]["ok"] is True and out["job-a"]["id"] == "job-a"
    assert out["job-a"]["result"]["models"]["sotd"]["mse"] < 1e-12
    assert out["job-b"]["ok"] is False and "too few samples" in out["job-b"]["error"]
    assert out["job-c"]["ok"] is False and "bad job file" in out["job-c"]["error"]
    assert "\n" not in out["job-c"]["error"]
    assert [p.name for p in (spool / "in").iterdir()] == [".job-d.json.tmp"]
    assert list((spool / "work").iterdir()) == []


def test_spool_requeues_a_job_left_claimed_by_a_killed_worker(tmp_path):
    spool = tmp_path / "s"
    SpoolWorker(spool)  # creates the layout
    (spool / "work" / "j1.json").write_text(json.dumps({"id": "j1", "payload": _exp()}))
    w = SpoolWorker(spool)
    assert (spool / "in" / "j1.json").exists()
    w.run(once=True)
    assert json.loads((spool / "out" / "j1.json").read_text())["ok"] is True


def test_worker_process_serves_until_sigterm(tmp_path):
    spool = tmp_path / "spool"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "identification", "worker", "--spool",
                             str(spool), "--poll", "0.05"], cwd=ROOT, env=env,
                            stderr=subprocess.PIPE, text=True)
    try:
        submit_job(spool, "live-1", {**_exp(), "models": ["fotd"]})
        res = wait_result(spool, "live-1", timeout=60)
        assert res["ok"] is True and "fotd" in res["result"]["models"]
        submit_job(spool, "live-2", {"t": "oops"})
        assert wait_result(spool, "live-2", timeout=30)["ok"] is False
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0
    assert "stopped after 2 job(s)" in err


def test_results_are_json_serialisable_and_finite():
    res = run_job(_exp())
    text = json.dumps(res, allow_nan=False)
    assert np.isfinite(json.loads(text)["models"]["sotd"]["mse"])


def test_spool_worker_survives_a_directory_job_and_an_unwritable_reply(tmp_path, monkeypatch):
    spool = tmp_path / "spool"
    (spool / "in" / "a-dir.json").mkdir(parents=True)  # not a job: must not kill the worker
    submit_job(spool, "b-good", {**_exp(), "models": ["fotd"]})
    submit_job(spool, "c-bad", 42)
    w = SpoolWorker(spool)
    import identification.worker as worker_mod

    real = worker_mod.write_result
    calls = []

    def flaky(path, result):  # the first reply of c-bad cannot be written
        calls.append(path.name)
        if path.name == "c-bad.json" and calls.count("c-bad.json") == 1:
            raise OSError("disk full")
        return real(path, result)

    monkeypatch.setattr(worker_mod, "write_result", flaky)
    w.run(once=True)
    out = {p.stem: json.loads(p.read_text()) for p in (spool / "out").glob("*.json")}
    assert out["b-good"]["ok"] is True
    assert out["c-bad"]["ok"] is False and "disk full" in out["c-bad"]["error"]
    assert list((spool / "work").iterdir()) == []
    assert (spool / "in" / "a-dir.json").is_dir()
