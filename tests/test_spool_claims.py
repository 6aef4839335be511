"""Spool claims hold with any number of workers, also after a SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from identification.spool import SpoolClaims, job_id_of
from identification.worker import SpoolWorker, submit_job

ROOT = Path(__file__).resolve().parents[1]


def _job(spool: Path, job_id: str) -> None:
    submit_job(spool, job_id, {"n": job_id})


def test_a_second_worker_never_takes_a_live_workers_job(tmp_path):
    _job(tmp_path, "j1")
    a = SpoolClaims(tmp_path)
    claim = a.claim()
    assert claim is not None and job_id_of(claim) == "j1"
    b = SpoolClaims(tmp_path)          # starts while a is busy (the version-1 bug)
    assert b.recover() == 0 and claim.exists()
    assert b.claim() is None
    SpoolWorker(tmp_path).claims.close()   # a real worker starting: the same
    assert claim.exists() and not (tmp_path / "in" / "j1.json").exists()
    a.finish(claim, {"id": "j1", "ok": True, "result": 1})
    assert not claim.exists() and (tmp_path / "out" / "j1.json").exists()
    b.close()


def test_a_dead_workers_job_is_requeued_once(tmp_path):
    _job(tmp_path, "j1")
    a = SpoolClaims(tmp_path)
    claim = a.claim()
    a.close()                          # the owner is gone (its lock released)
    b, c = SpoolClaims(tmp_path), SpoolClaims(tmp_path)
    assert b.recover() + c.recover() == 1
    assert c.claim() is not None and b.claim() is None
    b.close()
    c.close()
    assert not claim.exists()


def test_a_job_finished_before_the_kill_is_not_run_again(tmp_path):
    _job(tmp_path, "j1")
    a = SpoolClaims(tmp_path)
    claim = a.claim()
    (tmp_path / "out" / "j1.json").write_text(json.dumps({"id": "j1", "ok": True}))
    a.close()                          # killed after the result, before dropping the claim
    b = SpoolClaims(tmp_path)
    assert b.recover() == 0 and not claim.exists()
    assert b.claim() is None
    b.close()


def test_old_results_are_purged(tmp_path):
    c = SpoolClaims(tmp_path, result_ttl=60.0)
    old, new = tmp_path / "out" / "old.json", tmp_path / "out" / "new.json"
    old.write_text("{}")
    new.write_text("{}")
    os.utime(old, (time.time() - 120, time.time() - 120))
    assert c.purge_results() == 1 and not old.exists() and new.exists()
    c.close()


WORKER = r"""
import json, os, random, sys, time
from identification.spool import SpoolClaims, job_id_of
spool, ledger, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
rng = random.Random(seed)
claims = SpoolClaims(spool, recover_every=0.05)
claims.recover()
idle_since = time.monotonic()
while time.monotonic() - idle_since < 1.5:
    claims.housekeeping()
    claim = claims.claim()
    if claim is None:
        time.sleep(0.01)
        continue
    idle_since = time.monotonic()
    time.sleep(rng.uniform(0.005, 0.04))          # the "identification"
    job = job_id_of(claim)
    claims.finish(claim, {"id": job, "ok": True, "result": claims.owner})
    with open(ledger, "a") as fh:                  # after the result: a completion
        fh.write(f"{job} {claims.owner}\n")
"""


def test_exactly_once_with_four_workers_and_sigkills(tmp_path):
    """60 jobs, 4 worker processes, two of them SIGKILLed mid-run and replaced: every job
    gets exactly one result, and no job is completed twice."""
    spool, ledger = tmp_path / "spool", tmp_path / "ledger.txt"
    jobs = [f"job-{i:03d}" for i in range(60)]
    for j in jobs:
        _job(spool, j)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def start(seed: int) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-c", WORKER, str(spool), str(ledger),
                                 str(seed)], env=env, cwd=ROOT)

    procs = [start(i) for i in range(4)]
    deadline = time.monotonic() + 60
    while len(list((spool / "out").glob("*.json"))) < 10 and time.monotonic() < deadline:
        time.sleep(0.02)
    for p in procs[:2]:
        p.send_signal(signal.SIGKILL)      # killed with a claim in hand, most likely
        p.wait()
    procs += [start(10), start(11)]        # replacements start while the others are busy
    try:
        for p in procs[2:]:
            p.wait(timeout=120)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    results = sorted(p.stem for p in (spool / "out").glob("[!.]*.json"))
    assert results == jobs
    done = [line.split()[0] for line in ledger.read_text().splitlines()]
    assert len(done) == len(set(done))               # never completed twice
    assert set(done) <= set(jobs) and len(done) >= len(jobs) - 2  # (a kill after the result)
    assert list((spool / "in").glob("[!.]*")) == []
    assert list((spool / "work").glob("[!.]*")) == []  # no claim left behind
