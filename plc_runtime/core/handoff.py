"""Hand a job to another process and pick up its result in a later scan, never waiting.

Two ways, one ticket interface (``done()``, ``ok``, ``error``, ``result()``; none blocks
in real time, none raises a job's exception into the scan):

1. ``JobHandoff(executor=None)``: wraps any ``concurrent.futures.Executor``.  The default
   is a ``ProcessPoolExecutor`` with one worker started with the ``forkserver`` context
   (``spawn`` where forkserver does not exist), so the worker never inherits the
   runtime's threads, bus handles or locks, and with numpy's BLAS single-threaded
   (``identification.blas``: a BLAS thread pool would spin on the scan's core).  The pool
   is created on the first ``submit`` (a one-time cost of ~0.1 s) unless ``warm_up()``
   was called before the run; the executor calls ``warm_up()`` at start when a program
   has ``uses_handoff = True``.
   ``submit(fn, *args)`` -> ``Ticket``; ``fn`` and the args must be picklable
   (module-level functions).

   Simulated time: the result of a real process arrives after a *wall* time that has
   nothing to do with virtual time, which would make runs irreproducible.  So when the
   executor binds a SimClock, a ticket becomes ``done()`` exactly ``sim_latency_s`` of
   virtual time after its submission; at that instant ``done()`` waits (wall time only,
   virtual time stands still) for the future - at most ``sim_wait_s`` (then the ticket
   fails with a timeout).  Same seed, same result, same scan.

2. ``SpoolHandoff(spool_dir)``: a directory protocol for a worker that runs anywhere the
   directory is visible (``softplc worker --spool DIR``, another machine over NFS...).
   ``runtime: {handoff: spool, spool: DIR}`` selects it. In simulated time its tickets
   behave like the pool's: done ``sim_latency_s`` of virtual time after submission, then a
   wall-time wait for the result file (at most ``sim_wait_s``; none: a failed ticket).
   In real time the job file is written by a writer thread (see ``SpoolHandoff``).

Spool file protocol (version 1), everything UTF-8 JSON:

- Layout: ``DIR/in/`` (new jobs), ``DIR/work/`` (claimed jobs), ``DIR/out/`` (results).
  Whoever starts first creates the three directories (``mkdir -p``).
- Job ids match ``[A-Za-z0-9_-]{1,64}``; the runtime makes ``<prefix>-<12 hex>``.
- Submitting: the runtime writes ``{"id": "<id>", "payload": {...}}`` to
  ``DIR/in/.<id>.json.<random>.tmp`` and renames it to ``DIR/in/<id>.json`` (``os.replace``), so a
  job file is either absent or complete.  Files starting with ``.`` are never jobs.
- Claiming (version 2, ``identification.spool``): a worker picks ``DIR/in/*.json`` in
  name order and renames the file to ``DIR/work/<id>~<owner>.json``; the rename succeeds
  for exactly one worker (others get FileNotFoundError and move on).  Each worker holds
  an flock on ``DIR/work/.owner-<owner>.lock`` for its life; only a dead owner's claims
  are put back into ``DIR/in`` (or dropped when their result exists): exactly once with
  any number of workers, also after a SIGKILL.
- Result: the worker writes ``{"id": "<id>", "ok": true, "result": {...}}`` or
  ``{"id": "<id>", "ok": false, "error": "<one line>"}`` to a temporary file in
  ``DIR/out/``, renames it to ``DIR/out/<id>.json``, then deletes its claim.
- Picking up: the runtime's ``SpoolTicket.done()`` checks for ``DIR/out/<id>.json`` (one
  ``stat``, no waiting); when present it reads it once and deletes a good result (the
  workers delete results older than their ``--result-ttl``).  An unreadable, non-JSON or
  wrongly shaped result file makes the ticket done with ``ok = False`` and an error that
  says what is wrong; the file is left in place for inspection.

``Handoff`` and ``JobTicket`` are the protocols both kinds satisfy: the executor calls
``bind_clock`` and ``warm_up`` at start and ``shutdown`` at the end; a program calls
``submit`` and polls the ticket.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import logging
import multiprocessing
import os
import queue
import re
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from identification.blas import single_threaded_blas
from identification.fileio import write_json
from plc_runtime.core import lifeline

log = logging.getLogger(__name__)

__all__ = ["Handoff", "JobHandoff", "JobTicket", "SpoolHandoff", "SpoolTicket", "Ticket",
           "make_handoff", "spool_claim", "spool_dirs", "spool_finish"]


@runtime_checkable
class JobTicket(Protocol):
    """A submitted job, polled once per scan; nothing here blocks or raises in real time."""

    error: str | None

    def done(self) -> bool:
        """True once the result (or the failure) is available."""
        ...

    @property
    def ok(self) -> bool:
        """Done and succeeded."""
        ...

    def result(self) -> Any:
        """The job's value once done and successful, else None."""
        ...


@runtime_checkable
class Handoff(Protocol):
    """A non-blocking job hand-off as the executor drives it.

    ``bind_clock`` (at start: a simulated clock makes latencies virtual), ``warm_up``
    (before the first scan, when a program has ``uses_handoff``), ``shutdown`` (at the end
    of every run, also a failed start); ``submit`` returns a ``JobTicket`` at once.
    """

    def bind_clock(self, clock: Any) -> None: ...

    def warm_up(self) -> None: ...

    def shutdown(self) -> None: ...

    def submit(self, *args: Any, **kwargs: Any) -> JobTicket: ...

_ID_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _noop() -> int:
    return 0


class Ticket:
    """A submitted job: poll ``done()`` each scan, then read ``ok``/``result()``/``error``."""

    def __init__(self, future: cf.Future, handoff: JobHandoff, ready_at_ns: int | None) -> None:
        self._future = future
        self._handoff = handoff
        self._ready_at = ready_at_ns
        self._settled = False
        self._value: Any = None
        self.exception: BaseException | None = None
        self.error: str | None = None

    def done(self) -> bool:
        """True once the result (or the failure) is available; never waits in real time."""
        if self._settled:
            return True
        if self._ready_at is not None:
            clock = self._handoff.clock
            if clock is not None and clock.now_ns() < self._ready_at:
                return False
            # virtual time stands still: a wall wait is harmless (bounded, so a hung
            # worker cannot hang the simulation: the ticket then fails with a timeout)
            finished, _ = cf.wait([self._future], timeout=self._handoff.sim_wait_s)
            if not finished:
                self._settled = True
                self.error = (f"TimeoutError: no result within {self._handoff.sim_wait_s} s "
                              f"of wall time (simulated-time hand-off)")
                log.warning("hand-off job failed: %s", self.error)
                return True
        elif not self._future.done():
            return False
        self._settle()
        return True

    def _settle(self) -> None:
        self._settled = True
        if self._future.cancelled():
            self.error = "cancelled"
            return
        exc = self._future.exception()
        if exc is not None:
            self.exception = exc
            self.error = f"{type(exc).__name__}: {exc}"
            log.warning("hand-off job failed: %s", self.error)
        else:
            self._value = self._future.result()

    @property
    def ok(self) -> bool:
        """Done and succeeded."""
        return self.done() and self.error is None

    def result(self) -> Any:
        """The job's return value once done and successful; None while pending or failed."""
        return self._value if self.done() and self.error is None else None

    def cancel(self) -> bool:
        return self._future.cancel()


class JobHandoff:
    """Submit picklable jobs to a ``concurrent.futures.Executor`` without blocking the scan."""

    def __init__(self, executor: cf.Executor | None = None, *, max_workers: int = 1,
                 mp_context: str = "forkserver", sim_latency_s: float = 1.0,
                 sim_wait_s: float = 600.0) -> None:
        self._executor = executor
        self._owned = executor is None
        self._max_workers = max_workers
        self._mp_context = mp_context
        self.sim_latency_ns = round(sim_latency_s * 1e9)
        self.sim_wait_s = sim_wait_s
        self.clock: Any = None
        self.submitted = 0
        self._futures: list[cf.Future] = []  # of our own pool, to see running jobs at shutdown

    def bind_clock(self, clock: Any) -> None:
        """Called by the executor at start; a non-realtime clock enables virtual latency."""
        self.clock = clock

    def _pool(self) -> cf.Executor:
        if self._executor is None:
            methods = multiprocessing.get_all_start_methods()
            method = self._mp_context if self._mp_context in methods else "spawn"
            ctx = multiprocessing.get_context(method)
            single_threaded_blas()  # the worker's BLAS must not spin on the scan's core
            if method == "forkserver":
                lifeline.arm_forkserver(ctx)  # the forkserver dies with us (even SIGKILL)
            self._executor = cf.ProcessPoolExecutor(
                max_workers=self._max_workers, mp_context=ctx,
                initializer=lifeline.worker_init, initargs=(os.getpid(),))
        return self._executor

    def warm_up(self, timeout: float = 60.0) -> None:
        """Start the worker now (before the scans) so the first submit costs nothing."""
        self._pool().submit(_noop).result(timeout=timeout)

    def submit(self, fn: Any, *args: Any, **kwargs: Any) -> Ticket:
        """Queue ``fn(*args, **kwargs)`` in the worker; return at once with a Ticket."""
        ready = None
        clock = self.clock
        if clock is not None and not getattr(clock, "realtime", True):
            ready = clock.now_ns() + self.sim_latency_ns
        self.submitted += 1
        try:
            future = self._pool().submit(fn, *args, **kwargs)
            if self._owned:
                self._futures = [f for f in self._futures if not f.done()]
                self._futures.append(future)
        except Exception as exc:  # broken pool, shut down, unpicklable...: a failed ticket
            future = cf.Future()
            future.set_exception(exc)
        return Ticket(future, self, ready)

    def shutdown(self) -> None:
        """Stop our own pool without waiting for running jobs (cancel the queued ones).

        A job still running (a session that gave up waiting: identify_timeout) would keep
        its worker process alive, and the interpreter's exit would wait for it - forever
        for a hung job; so the worker processes of our own pool are terminated then."""
        if self._owned and self._executor is not None:
            ex = self._executor
            self._executor = None
            running = any(not f.done() for f in self._futures)
            procs = list((getattr(ex, "_processes", None) or {}).values()) if running else []
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(timeout=2.0)
        self._futures.clear()


def make_handoff(kind: str, sim_latency_s: float = 1.0,
                 spool: str | os.PathLike[str] | None = None) -> Handoff | None:
    """The hand-off a config asks for: ``process`` (default pool), ``thread``, ``spool``
    (a directory served by ``softplc worker --spool DIR``) or ``none``."""
    if kind == "none":
        return None
    if kind == "spool":
        return SpoolHandoff(spool or "spool", sim_latency_s=sim_latency_s)
    if kind == "thread":
        return JobHandoff(cf.ThreadPoolExecutor(max_workers=1), sim_latency_s=sim_latency_s)
    return JobHandoff(sim_latency_s=sim_latency_s)


# --- the spool directory ----------------------------------------------------------------
def _atomic_write_json(path: Path, data: dict[str, Any]) -> None:
    """Job and result files: standard JSON (NaN -> null), a dot-file then ``os.replace``."""
    write_json(path, data, indent=None)


def spool_dirs(spool: str | os.PathLike[str]) -> tuple[Path, Path, Path]:
    """Create (if needed) and return DIR/in, DIR/work, DIR/out."""
    root = Path(spool)
    dirs = (root / "in", root / "work", root / "out")
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
    return dirs


class SpoolTicket:
    """A job in the spool directory; same polling interface as Ticket."""

    def __init__(self, job_id: str, out_path: Path, handoff: Any = None,
                 ready_at_ns: int | None = None) -> None:
        self.id = job_id
        self.path = out_path
        self._handoff = handoff
        self._ready_at = ready_at_ns
        self._settled = False
        self._value: Any = None
        self.error: str | None = None

    def done(self) -> bool:
        if self._settled:
            return True
        if self._ready_at is not None:  # simulated time: as Ticket, see the module doc
            if self._handoff.clock.now_ns() < self._ready_at:
                return False
            deadline = time.monotonic() + self._handoff.sim_wait_s
            while not self.path.exists() and time.monotonic() < deadline:
                time.sleep(0.01)  # wall time only: virtual time stands still
            if not self.path.exists():
                self._settled = True
                self.error = (f"no result in {self.path.parent} within "
                              f"{self._handoff.sim_wait_s:g} s (is the worker running?)")
                return True
        elif not self.path.exists():
            return False
        self._settled = True
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            self.error = f"unreadable result file {self.path}: {exc}"
            return True
        if not isinstance(data, dict) or not isinstance(data.get("ok"), bool):
            self.error = f"result file {self.path}: not a mapping with a boolean 'ok'"
        elif data.get("id") != self.id:
            self.error = f"result file {self.path}: id {data.get('id')!r} != {self.id!r}"
        elif data["ok"]:
            self._value = data.get("result")
            self.path.unlink(missing_ok=True)  # consumed: results do not pile up in out/
        else:
            self.error = str(data.get("error") or "worker reported a failure without a message")
        if self.error:
            log.warning("spool job %s failed: %s", self.id, self.error)
        return True

    @property
    def ok(self) -> bool:
        return self.done() and self.error is None

    def result(self) -> Any:
        return self._value if self.done() and self.error is None else None


class SpoolHandoff:
    """Runtime side of the spool protocol: ``submit(payload)`` -> SpoolTicket.

    Writing a job (JSON encoding, fsync) takes tens of ms for a long experiment. On the
    real-time clock ``warm_up()`` (called by the executor before the first scan) starts
    one writer thread, and ``submit`` only queues the job for it; ``shutdown()`` writes
    what is queued and stops the thread. Otherwise (simulated time, no executor) the job
    is written in ``submit`` itself. ``prepare`` (e.g. a NaN -> null conversion) is
    applied to the payload by whoever writes it, so it costs the scan nothing either.
    """

    def __init__(self, spool: str | os.PathLike[str], prefix: str = "job", *,
                 sim_latency_s: float = 1.0, sim_wait_s: float = 60.0) -> None:
        if not _ID_RE.match(prefix):
            raise ValueError(f"spool prefix {prefix!r} must match {_ID_RE.pattern}")
        self.inbox, self.work, self.outbox = spool_dirs(spool)
        self.prefix = prefix
        self.sim_latency_ns = round(sim_latency_s * 1e9)
        self.sim_wait_s = sim_wait_s
        self.clock: Any = None
        self._queue: queue.SimpleQueue[Any] | None = None
        self._writer: threading.Thread | None = None

    def bind_clock(self, clock: Any) -> None:
        """Called by the executor at start; a non-realtime clock enables virtual latency."""
        self.clock = clock

    def warm_up(self) -> None:
        """Real time: start the writer thread before the first scan (not in one)."""
        if self._writer is not None or not getattr(self.clock, "realtime", False):
            return
        self._queue = queue.SimpleQueue()
        self._writer = threading.Thread(target=self._write_loop, name="spool-writer",
                                        daemon=True)
        self._writer.start()

    def shutdown(self, timeout: float = 10.0) -> None:
        """Write the queued jobs, then stop the writer thread."""
        if self._writer is not None and self._queue is not None:
            self._queue.put(None)
            self._writer.join(timeout)
        self._writer = None
        self._queue = None

    def _write_loop(self) -> None:
        q = self._queue
        assert q is not None
        while (item := q.get()) is not None:
            self._write(*item)

    def _write(self, ticket: SpoolTicket, payload: Any, prepare: Any) -> None:
        try:
            data = prepare(payload) if prepare is not None else payload
            _atomic_write_json(self.inbox / f"{ticket.id}.json",
                               {"id": ticket.id, "payload": data})
        except Exception as exc:
            # spool gone, disk full, a payload JSON cannot hold...: a failed ticket, as the
            # pool's submit gives, never an exception into the scan that submitted
            ticket.error = f"cannot write the job to {self.inbox}: {type(exc).__name__}: {exc}"
            ticket._settled = True
            log.warning("spool job %s failed: %s", ticket.id, ticket.error)

    def submit(self, payload: dict[str, Any], job_id: str | None = None, *,
               prepare: Any = None) -> SpoolTicket:
        """Write (or, in real time after ``warm_up``, queue) the job atomically; return at
        once."""
        job_id = job_id or f"{self.prefix}-{uuid.uuid4().hex[:12]}"
        if not _ID_RE.match(job_id):
            raise ValueError(f"job id {job_id!r} must match {_ID_RE.pattern}")
        ready = None
        clock = self.clock
        if clock is not None and not getattr(clock, "realtime", True):
            ready = clock.now_ns() + self.sim_latency_ns
        ticket = SpoolTicket(job_id, self.outbox / f"{job_id}.json", self, ready)
        if self._queue is not None:
            self._queue.put((ticket, payload, prepare))
        else:
            self._write(ticket, payload, prepare)
        return ticket


_claims: dict[str, Any] = {}


def _claims_for(spool: str | os.PathLike[str]) -> Any:
    from identification.spool import SpoolClaims  # the protocol's one home (worker side)

    key = str(Path(spool).resolve())
    if key not in _claims:
        _claims[key] = SpoolClaims(spool)
    return _claims[key]


def spool_claim(spool: str | os.PathLike[str]) -> tuple[str, dict[str, Any]] | None:
    """Worker side, for tests and Python workers: claim the next job, or None (the claim
    protocol of ``identification.spool``: exactly once with any number of workers)."""
    claims = _claims_for(spool)
    path = claims.claim()
    if path is None:
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    return str(data["id"]), data.get("payload", {})


def spool_finish(spool: str | os.PathLike[str], job_id: str, *, result: Any = None,
                 error: str | None = None) -> None:
    """Worker side: write the result file atomically and drop the claimed job."""
    from identification.spool import job_id_of

    claims = _claims_for(spool)
    data: dict[str, Any] = {"id": job_id, "ok": error is None}
    if error is None:
        data["result"] = result
    else:
        data["error"] = error
    _atomic_write_json(claims.outbox / f"{job_id}.json", data)
    for claim in claims.work.glob(f"{job_id}*.json"):
        if job_id_of(claim) == job_id:
            claims.release(claim)
