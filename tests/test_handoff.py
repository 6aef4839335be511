"""Non-blocking job hand-off: process pool tickets, virtual-time determinism, spool files."""

import concurrent.futures as cf
import json
import math
import operator
import threading
import time

import pytest

from plc_runtime.core.clock import SimClock
from plc_runtime.core.executor import Executor
from plc_runtime.core.handoff import (
    JobHandoff,
    SpoolHandoff,
    spool_claim,
    spool_finish,
)
from plc_runtime.core.image import ImageVar, ProcessImage
from plc_runtime.core.program import Program
from plc_runtime.core.task import Task


def fake_scans(ticket, max_scans=5000, period=0.002):
    """Poll like a scan loop would; return how many scans it took (never waits itself)."""
    for k in range(max_scans):
        t0 = time.perf_counter()
        done = ticket.done()
        assert time.perf_counter() - t0 < 0.5  # a poll is never a wait (generous bound)
        if done:
            return k
        time.sleep(period)
    raise AssertionError("job did not finish")


@pytest.fixture(scope="module")
def pool_handoff():
    h = JobHandoff()  # default: ProcessPoolExecutor, 1 worker, forkserver
    h.warm_up()
    yield h
    h.shutdown()


def test_process_pool_result_and_error(pool_handoff):
    ok = pool_handoff.submit(math.factorial, 20)
    bad = pool_handoff.submit(operator.truediv, 1, 0)
    fake_scans(ok)
    fake_scans(bad)
    assert ok.ok and ok.error is None and ok.result() == 2432902008176640000
    assert not bad.ok and bad.result() is None  # not raised into the scan
    assert bad.error.startswith("ZeroDivisionError") and isinstance(bad.exception,
                                                                    ZeroDivisionError)


def test_pending_ticket_is_not_done_and_has_no_result():
    gate = threading.Event()
    pool = cf.ThreadPoolExecutor(1)
    h = JobHandoff(pool)
    t = h.submit(gate.wait, 10)
    assert t.done() is False and t.result() is None and t.error is None
    gate.set()
    fake_scans(t)
    assert t.result() is True
    pool.shutdown()


def test_unpicklable_job_is_a_failed_ticket(pool_handoff):
    t = pool_handoff.submit(lambda: 1)  # lambdas cannot go to another process
    fake_scans(t)
    assert not t.ok and t.error


def test_virtual_latency_makes_sim_runs_deterministic():
    """In simulated time a ticket is done exactly handoff_latency after its submission."""

    class Submitter(Program):
        def __init__(self):
            self.ticket = None
            self.seen_at = None

        def run(self, ctx):
            if ctx.cycle == 3:
                self.ticket = ctx.handoff.submit(math.factorial, 10)
            elif self.ticket is not None and self.seen_at is None and self.ticket.done():
                self.seen_at = (ctx.cycle, ctx.now, self.ticket.result())

    pool = cf.ThreadPoolExecutor(1)
    prog = Submitter()
    img = ProcessImage([ImageVar("u", "REAL", 0.0, "output")])
    handoff = JobHandoff(pool, sim_latency_s=0.5)
    Executor(img, [Task("t", 0.1, [prog])], SimClock(), handoff=handoff, duration=2.0).run()
    assert prog.seen_at == (8, 0.8, 3628800)  # submitted at 0.3 s, done at 0.8 s
    pool.shutdown()


def test_spool_round_trip_with_a_fake_worker(tmp_path):
    spool = SpoolHandoff(tmp_path, prefix="tune")
    stop = threading.Event()

    def worker():
        while not stop.is_set():
            job = spool_claim(tmp_path)
            if job is None:
                time.sleep(0.002)
                continue
            job_id, payload = job
            if payload.get("x") is None:
                spool_finish(tmp_path, job_id, error="payload has no x")
            else:
                spool_finish(tmp_path, job_id, result={"square": payload["x"] ** 2})

    th = threading.Thread(target=worker, daemon=True)
    th.start()
    try:
        good = spool.submit({"x": 7})
        bad = spool.submit({"y": 1})
        assert good.id.startswith("tune-") and not (tmp_path / "in" / f".{good.id}.json.tmp")\
            .exists()
        fake_scans(good)
        fake_scans(bad)
    finally:
        stop.set()
        th.join(2)
    assert good.ok and good.result() == {"square": 49}
    assert not bad.ok and bad.error == "payload has no x" and bad.result() is None
    assert list((tmp_path / "in").iterdir()) == []
    assert list((tmp_path / "work").glob("[!.]*")) == []  # no claim left (only owner locks)
    # a good result is deleted once read (results do not stay in out/ for ever);
    # a failed one stays for inspection
    assert not (tmp_path / "out" / f"{good.id}.json").exists()
    assert json.loads((tmp_path / "out" / f"{bad.id}.json").read_text()) == {
        "id": bad.id, "ok": False, "error": "payload has no x"}


def test_spool_job_file_format(tmp_path):
    t = SpoolHandoff(tmp_path).submit({"log": "a.csv"}, job_id="j1")
    assert json.loads((tmp_path / "in" / "j1.json").read_text()) == {
        "id": "j1", "payload": {"log": "a.csv"}}
    assert t.done() is False
    with pytest.raises(ValueError, match="job id"):
        SpoolHandoff(tmp_path).submit({}, job_id="../evil")


@pytest.mark.parametrize("content,reason", [
    ("{not json", "unreadable result file"),
    ('{"id": "j2", "result": 1}', "boolean 'ok'"),
    ('{"id": "other", "ok": true, "result": 1}', "id 'other' != 'j2'"),
])
def test_malformed_result_file_is_an_error_not_an_exception(tmp_path, content, reason):
    t = SpoolHandoff(tmp_path).submit({}, job_id="j2")
    (tmp_path / "out" / "j2.json").write_text(content)
    assert t.done() is True and not t.ok and reason in t.error


def test_sim_wait_is_bounded_for_a_hung_job():
    gate = threading.Event()
    pool = cf.ThreadPoolExecutor(1)
    clock = SimClock()
    h = JobHandoff(pool, sim_latency_s=0.1, sim_wait_s=0.05)
    h.bind_clock(clock)
    t = h.submit(gate.wait, 10)
    assert t.done() is False  # virtual time has not reached the latency yet
    clock.advance(100_000_000)
    assert t.done() is True and not t.ok and "TimeoutError" in t.error
    gate.set()
    pool.shutdown()


def test_spool_submit_that_cannot_write_is_a_failed_ticket_not_an_exception(tmp_path):
    spool = SpoolHandoff(tmp_path)
    (tmp_path / "in").rmdir()  # the spool directory vanished (unmounted share, cleanup...)
    t = spool.submit({"x": 1}, job_id="j3")
    assert t.done() is True and not t.ok and t.result() is None
    assert "cannot write the job" in t.error
    bad = SpoolHandoff(tmp_path / "other").submit({"x": object()}, job_id="j4")
    assert bad.done() and not bad.ok and "TypeError" in bad.error


def test_shutdown_does_not_leave_a_running_job_behind():
    """A job still running at shutdown (the session gave up waiting) must not keep the
    worker process alive: the interpreter's exit would wait for it."""
    h = JobHandoff()
    h.warm_up()
    procs = list(h._executor._processes.values())
    t = h.submit(time.sleep, 60)
    deadline = time.monotonic() + 10
    while not t._future.running() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert t._future.running()
    h.shutdown()
    assert procs and not any(p.is_alive() for p in procs)


def test_realtime_spool_submit_leaves_the_writing_to_a_thread(tmp_path, monkeypatch):
    """Encoding and fsyncing a long experiment takes tens of ms: in real time the scan
    only queues it; the writer thread (started by warm_up) writes, shutdown flushes."""
    import plc_runtime.core.handoff as ho
    from plc_runtime.core.clock import RealTimeClock

    writers = []
    real_write = ho._atomic_write_json

    def spy(path, data):
        writers.append(threading.current_thread().name)
        real_write(path, data)

    monkeypatch.setattr(ho, "_atomic_write_json", spy)
    spool = SpoolHandoff(tmp_path)
    spool.bind_clock(RealTimeClock(lower_slack=False))
    spool.warm_up()
    t = spool.submit({"y": [1.0, math.nan]}, job_id="rt1",
                     prepare=lambda p: {"y": [None if v != v else v for v in p["y"]]})
    bad = spool.submit({"x": object()}, job_id="rt2")
    spool.shutdown()
    assert writers == ["spool-writer", "spool-writer"]
    assert json.loads((tmp_path / "in" / "rt1.json").read_text()) == {
        "id": "rt1", "payload": {"y": [1.0, None]}}
    assert t.done() is False  # written, waiting for a worker
    assert bad.done() and not bad.ok and "TypeError" in bad.error


_BLAS_PROBE = """
import os, sys
from plc_runtime.core.handoff import JobHandoff
h = JobHandoff()
try:
    t = h.submit(os.getenv, sys.argv[1])
    while not t.done():
        pass
    print(t.result())
finally:
    h.shutdown()
"""


@pytest.mark.parametrize("preset, seen", [(None, "1"), ("3", "3")])
def test_the_worker_runs_a_single_threaded_blas_unless_the_user_sized_it(preset, seen):
    # a fresh runtime process: the worker's fork server starts with the variables set
    # (numpy reads them at import); a value the user gave is kept
    import os
    import subprocess
    import sys

    from identification.blas import BLAS_THREADS

    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREADS}
    if preset is not None:
        env["OPENBLAS_NUM_THREADS"] = preset
    out = subprocess.run([sys.executable, "-c", _BLAS_PROBE, "OPENBLAS_NUM_THREADS"],
                         env=env, capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == seen, out.stderr
