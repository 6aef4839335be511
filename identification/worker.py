"""The identification worker: one job, many jobs in parallel, and the spool service.

``run_job(payload)``: payload is a log path, an experiment dict (the sequencer's
``{"t","u","y","phase","meta"}``) or ``{"experiment": dict | "log": path, "models": [...],
"true_model": [num, den, delay], "threshold_ms": 2.0}`` (``threshold_ms``: the worst M_s over
the model set at which the tuning is certain).  Returns the result dict; raises
LogError/JobError.

``identify_many(logs, executor=None, **kw)`` maps :func:`run_job` over any
``concurrent.futures.Executor`` (default: a ProcessPoolExecutor) or a
``dask.distributed.Client`` (its ``submit``/``gather``), results in input order; a failed
job gives ``{"ok": False, "error": ...}`` in its place instead of losing the batch.

``replay_log(path, ...)`` is what ``softplc replay LOG`` computes; ``replay_job(item)``
(``item`` from ``pack_log``: the log's bytes, so a remote worker need not see the file)
is its never-raising form that ``softplc replay LOG... --dask`` maps over a cluster with
``map_jobs`` (results in input order, a lost job an error entry, never the batch lost).

Spool hand-off (``softplc worker --spool DIR``, protocol of ``plc_runtime/core/handoff.py``):
the runtime writes DIR/in/<id>.json ``{"id", "payload"}`` (atomically; names starting with
"." are never jobs); the worker claims jobs in name order by renaming into DIR/work/, writes
DIR/out/<id>.json ``{"id", "ok", "result" | "error"}`` atomically, then deletes the
claim.  Claims hold with any number of workers and survive a SIGKILL (exactly once:
see ``identification.spool``).  A job that fails (bad JSON, bad log, any exception)
gives ``"ok": false`` with the message; the worker keeps going.  SIGTERM/SIGINT finish
the current job and stop cleanly; ``once=True`` processes what is there and returns.
A job left in DIR/work/ by a dead worker (its owner lock is free) is put back into DIR/in/
(at start and every few seconds), unless its result exists; results older than
``result_ttl`` (7 days) are deleted.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterable
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from .errors import IdentificationError, JobError, LogError
from .experiment import Experiment
from .identify import identify, write_result
from .models import KINDS
from .result import IdentifyJob
from .spool import SpoolClaims, job_id_of


def _parse_job(payload: Any) -> tuple[Experiment, IdentifyJob]:
    from .experiment import validate
    from .readers import read_log

    job = IdentifyJob.from_payload(payload)
    if job.log is not None:
        return read_log(job.log), job
    return validate(Experiment.from_dict(job.experiment, source=job.source)), job


def run_job(payload: Any, **kw: Any) -> dict[str, Any]:
    """Identify one experiment (see module doc); keyword arguments go to ``identify``.
    A job that carries the previous checkpoint's answer (``previous``) gets the two
    answers' agreement (``agreement``: :func:`.certainty.checkpoint_agreement`)."""
    exp, job = _parse_job(payload)
    opts = job.options()
    opts.update(kw)
    result = identify(exp, **opts)
    if job.previous is not None:
        from .certainty import checkpoint_agreement

        result["agreement"] = checkpoint_agreement(dict(job.previous), result)
    return result


def safe_job(payload: Any, **kw: Any) -> dict[str, Any]:
    """:func:`run_job` that never raises: ``{"ok": True, "result"}`` or ``{"ok": False,
    "error"}``."""
    try:
        return {"ok": True, "result": run_job(payload, **kw)}
    except IdentificationError as exc:
        return {"ok": False, "error": str(exc), "kind": type(exc).__name__}
    except Exception as exc:  # noqa: BLE001 - a bad job must never kill the worker
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "kind": "internal",
                "traceback": traceback.format_exc(limit=5)}


def identify_many(logs: Iterable[Any], executor: Executor | Any | None = None,
                  **kw: Any) -> list[dict[str, Any]]:
    """Identify many logs/experiments in parallel; ``safe_job`` results in input order.

    ``executor``: any concurrent.futures.Executor, or a dask.distributed Client (anything
    with ``submit`` and ``gather``).  None: a ProcessPoolExecutor (forkserver, so the
    workers never inherit the caller's threads or locks), shut down afterwards.
    """
    return map_jobs(safe_job, list(logs), executor, **kw)


def map_jobs(fn: Any, items: list[Any], executor: Executor | Any | None = None,
             max_workers: int | None = None, **kw: Any) -> list[dict[str, Any]]:
    """``fn(item, **kw)`` for every item through ``executor`` (see :func:`identify_many`;
    ``max_workers`` sizes the own pool), the results in input order.  A job whose future
    fails (a worker process killed, a Dask worker lost, an unpicklable result) gives
    ``{"ok": False, "error": ..., "kind": "internal"}`` in its place: one lost job never
    loses the others."""
    own = executor is None
    if own:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from .blas import single_threaded_blas

        single_threaded_blas()  # the fork server and the workers inherit it
        methods = multiprocessing.get_all_start_methods()
        method = "forkserver" if "forkserver" in methods else "spawn"
        n = max_workers or min(len(items), os.cpu_count() or 1) or 1
        executor = ProcessPoolExecutor(max_workers=n,
                                       mp_context=multiprocessing.get_context(method))
    assert executor is not None
    try:
        futures = [executor.submit(fn, item, **kw) for item in items]
        out = []
        for fut in futures:
            try:
                out.append(fut.result())
            except Exception as exc:  # noqa: BLE001 - the job's own errors come as dicts
                out.append({"ok": False, "error": f"{type(exc).__name__}: {exc}",
                            "kind": "internal"})
        return out
    finally:
        if own:
            executor.shutdown()


# --- softplc replay: one log, and many logs on a pool or a Dask cluster ---------------------
def replay_log(path: str | os.PathLike[str], *, read_options: dict[str, Any] | None = None,
               longest_segment: bool = False, models: tuple[str, ...] = KINDS,
               true_model: Any = None, with_bode: bool = True,
               direction: str = "direct", accept: Iterable[str] = ()
               ) -> tuple[Any, dict[str, Any]]:
    """What ``softplc replay LOG`` computes: read the log, check the record, identify,
    annotate (schema version, units, K/T/L, flags), JSON-safe; (the Identification, its
    result dict).  ``accept``: record-flag codes identified anyway (``"*"``: all); an
    accepted flag is in the result's ``flags`` and the record's status and longest run of
    identical samples in ``experiment.record``.  Raises LogError (bad log; FlaggedRecord
    for a refused record) or ArithmeticError/LinAlgError/ValueError (no model fits)."""
    from .identify import identify_full
    from .readers import read_log
    from .report import annotate, json_safe

    exp = read_log(path, longest_segment=longest_segment, accept=accept,
                   **(read_options or {}))
    ident = identify_full(exp, models=models, true_model=true_model, with_bode=with_bode)
    result = ident.result
    imported = exp.meta.get("import") or {}
    for key in ("missing_samples", "segment"):
        if key in exp.meta:
            result["experiment"][key] = exp.meta[key]
    if imported:
        result["experiment"]["import"] = imported
    result["experiment"]["record"] = {"status": exp.meta.get("record_status", "ok"),
                                      "held_run": exp.meta.get("held_run")}
    annotate(result, units=imported.get("units"), direction=direction)
    result["flags"] = list(exp.meta.get("record_flags") or []) + result["flags"]
    result = json_safe(result)
    ident.result = result
    return ident, result


def pack_log(path: str, dbc: str | None = None) -> dict[str, Any]:
    """A log as a job for a machine that may not see this file system: its bytes, its meta
    sidecar's (``<log>.meta.json`` / ``<stem>.meta.json``) and the DBC's when given."""
    from .readers import sidecar_paths

    p = Path(path)
    item: dict[str, Any] = {"name": str(path), "data": p.read_bytes(), "sidecars": []}
    for side in sidecar_paths(str(p)):
        if side.is_file():
            item["sidecars"].append((side.name, side.read_bytes()))
            break  # the first one found is the one read_log reads
    if dbc:
        item["dbc"] = Path(dbc).read_bytes()
    return item


def replay_job(item: dict[str, Any], **options: Any) -> dict[str, Any]:
    """One log of ``softplc replay LOG... --dask``, on any worker: never raises.

    ``item`` from :func:`pack_log`; the files are written to a temporary directory under
    their own names, identified with :func:`replay_log` (``options``: its keywords), and
    removed.  Returns ``{"ok": True, "result"}`` or ``{"ok": False, "error", "kind"}``, the
    error naming the log as the caller gave it."""
    import tempfile

    import numpy as np

    name = str(item.get("name", "<log>"))
    with tempfile.TemporaryDirectory(prefix="softplc-replay-") as tmp:
        path = Path(tmp) / Path(name).name
        try:
            path.write_bytes(item["data"])
            for side_name, data in item.get("sidecars") or []:
                (Path(tmp) / Path(side_name).name).write_bytes(data)
            read_options = dict(options.pop("read_options", None) or {})
            if item.get("dbc") is not None:
                dbc = Path(tmp) / "log.dbc"
                dbc.write_bytes(item["dbc"])
                read_options["dbc"] = str(dbc)
            _, result = replay_log(path, read_options=read_options, **options)
        except LogError as exc:
            return {"ok": False, "error": str(exc).replace(str(path), name), "kind": "LogError"}
        except (ArithmeticError, np.linalg.LinAlgError, ValueError) as exc:
            return {"ok": False, "kind": "identification",
                    "error": f"{name}: identification failed ({type(exc).__name__}: "
                             f"{str(exc).replace(str(path), name)})"}
        except Exception as exc:  # noqa: BLE001 - one bad log never ends the others
            return {"ok": False, "kind": "internal",
                    "error": f"{name}: {type(exc).__name__}: {exc}".replace(str(path), name)}
    result.setdefault("experiment", {})["source"] = name
    return {"ok": True, "result": result}


class SpoolWorker:
    """The spool-directory service (see module doc)."""

    def __init__(self, spool: str | os.PathLike[str], poll: float = 0.2, *,
                 result_ttl: float = 7 * 86400.0, **kw: Any) -> None:
        self.root = Path(spool)
        self.claims = SpoolClaims(self.root, result_ttl=result_ttl)
        self.inbox, self.work, self.outbox = self.claims.inbox, self.claims.work, \
            self.claims.outbox
        self.poll = poll
        self.kw = kw
        self.stop_event = threading.Event()
        self.processed = 0
        self.claims.recover()  # a killed worker's claimed job: retry it (live ones: never)

    def _claim(self) -> Path | None:
        return self.claims.claim()

    def handle(self, job: Path) -> dict[str, Any]:
        stem = job_id_of(job)
        job_id = stem
        try:
            data = json.loads(job.read_text(encoding="utf-8"))
            if not isinstance(data, dict) or "payload" not in data:
                raise JobError('job file must hold {"id": ..., "payload": ...}')
            job_id = str(data.get("id", job_id))
            out = safe_job(data["payload"], **self.kw)
        except (OSError, ValueError, JobError) as exc:
            out = {"ok": False, "error": f"{job.name}: bad job file ({exc})", "kind": "JobError"}
        if not out["ok"]:
            out["error"] = " ".join(str(out["error"]).split())  # one line, as the protocol says
        reply = {"id": job_id, **out}
        write_result(self.outbox / f"{stem}.json", reply)
        self.claims.release(job)
        self.processed += 1
        return reply

    def run(self, once: bool = False) -> int:
        """Serve until stopped (or, with ``once``, until the inbox is empty); jobs done."""
        self.claims.open()
        try:
            return self._serve(once)
        finally:
            self.claims.close()

    def _serve(self, once: bool) -> int:
        while not self.stop_event.is_set():
            job = self._claim()
            if job is None:
                if once:
                    break
                self.claims.housekeeping()  # dead workers' claims, old results
                self.stop_event.wait(self.poll)
                continue
            try:
                self.handle(job)
            except Exception as exc:  # noqa: BLE001 - e.g. the reply cannot be written
                print(f"worker: job {job.name} failed:\n{traceback.format_exc(limit=5)}",
                      file=sys.stderr)
                reply = {"id": job_id_of(job), "ok": False, "kind": "internal",
                         "error": " ".join(f"{type(exc).__name__}: {exc}".split())}
                try:  # a plain error reply, so the runtime is not left waiting
                    write_result(self.outbox / f"{job_id_of(job)}.json", reply)
                except Exception:  # noqa: BLE001
                    pass
                try:
                    job.unlink(missing_ok=True)
                except OSError:
                    pass
        return self.processed

    def install_signal_handlers(self) -> None:
        def stop(signum, frame):  # noqa: ARG001
            self.stop_event.set()

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)


def submit_job(spool: str | os.PathLike[str], job_id: str, payload: Any) -> Path:
    """Client side of the hand-off: write DIR/in/<id>.json atomically."""
    inbox = Path(spool) / "in"
    inbox.mkdir(parents=True, exist_ok=True)
    path = inbox / f"{job_id}.json"
    write_result(path, {"id": job_id, "payload": payload})
    return path


def wait_result(spool: str | os.PathLike[str], job_id: str, timeout: float = 60.0,
                poll: float = 0.05) -> dict[str, Any]:
    """Wait for DIR/out/<id>.json and return it (raises TimeoutError)."""
    path = Path(spool) / "out" / f"{job_id}.json"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists():
            return json.loads(path.read_text(encoding="utf-8"))
        time.sleep(poll)
    raise TimeoutError(f"no result for job {job_id} in {timeout} s")


__all__ = ["LogError", "SpoolWorker", "identify_many", "map_jobs", "pack_log", "replay_job",
           "replay_log", "run_job", "safe_job", "submit_job", "wait_result"]
