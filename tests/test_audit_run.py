"""The audit over many records: the bounded map, the local pool, a scheduler's address."""

from __future__ import annotations

import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from identification.audit.run import BLAS_THREADS, local_pool, map_bounded
from identification.audit.simulate import make_case, simulate_loop
from plc_runtime.apps.cli import main


class _Counter:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.now = self.most = 0
        self.prepared: list[int] = []

    def job(self, item: int, scale: int = 1) -> dict[str, object]:
        with self.lock:
            self.now += 1
            self.most = max(self.most, self.now)
        time.sleep(0.002 * (item % 3))
        with self.lock:
            self.now -= 1
        if item == 5:
            raise RuntimeError("worker lost")
        return {"ok": True, "value": item * scale}

    def prepare(self, item: int) -> int:
        self.prepared.append(item)
        return item


def test_map_bounded_keeps_the_order_bounds_the_jobs_in_flight_and_reports_a_lost_job():
    c = _Counter()
    with ThreadPoolExecutor(8) as ex:
        out = map_bounded(c.job, list(range(20)), ex, 3, prepare=c.prepare, scale=10)
    assert [r.get("value") for r in out] == [i * 10 if i != 5 else None for i in range(20)]
    assert out[5] == {"ok": False, "error": "RuntimeError: worker lost", "kind": "internal"}
    assert c.most <= 3
    assert c.prepared == list(range(20))


def test_local_pool_workers_run_a_single_threaded_blas():
    with local_pool(1) as pool:
        got = [pool.submit(os.getenv, var).result() for var in BLAS_THREADS]
    assert got == [os.environ[var] for var in BLAS_THREADS]
    assert all(v is not None for v in got)


def _write(path, rec):
    rows = np.column_stack([1.7e9 + rec["t"], rec["pv"], rec["sp"], rec["cv"]])
    with open(path, "w") as fh:
        fh.write("Time,TIC-1.PV,TIC-1.SP,TIC-1.OP\n")
        np.savetxt(fh, rows, fmt=("%.0f", "%.4f", "%.4f", "%.3f"), delimiter=",")
    return str(path)


def test_audit_at_a_schedulers_address_ships_the_records_and_matches_the_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    logs = [_write(tmp_path / f"{label}{seed}.csv", simulate_loop(make_case(label, seed)))
            for label, seed in (("saturated", 11), ("disturbance", 11), ("saturated", 12))]
    assert main(["audit", *logs, "--json", str(tmp_path / "p.json"), "--jobs", "2"]) == 0
    pool = json.loads((tmp_path / "p.json").read_text())
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        assert main(["audit", *logs, "--json", str(tmp_path / "d.json"),
                     "--dask", address]) == 0
    remote = json.loads((tmp_path / "d.json").read_text())
    assert [lp["verdict"] for lp in remote["loops"]] == ["saturated", "disturbance",
                                                          "saturated"]
    assert remote["loops"] == pool["loops"]


def test_two_local_cluster_audits_in_a_fresh_process_leave_dasks_settings_whole(tmp_path):
    """dask's settings are changed for the cluster and restored: in a process that has not
    imported distributed yet, the restore must keep its defaults (the second audit needs
    them)."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("distributed") is None:
        pytest.skip("distributed is not installed")
    logs = [_write(tmp_path / f"{label}.csv", simulate_loop(make_case(label, 11)))
            for label in ("saturated", "disturbance")]
    code = (
        "import sys\n"
        "from plc_runtime.apps.cli import main\n"
        "for k in range(2):\n"
        f"    assert main(['audit', *{logs!r}, '--json', f'{tmp_path}/{{k}}.json',\n"
        "                 '--dask', 'local', '--jobs', '1']) == 0\n"
        "import dask.config\n"
        "assert dask.config.get('distributed.worker.profile.enabled') is True\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert json.loads((tmp_path / "1.json").read_text())["loops"][1]["verdict"] == "disturbance"
