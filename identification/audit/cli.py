"""``softplc audit LOG... --json OUT [--out DIR] ...``: which loops to act on, and how.

Each record is audited by :func:`audit_job` (:func:`audit_records`): in this process for a
single record, else on the audit's local process pool (``--jobs``,
:func:`identification.audit.run.local_pool`) or a Dask cluster (``--dask ADDRESS|local``,
:func:`identification.cluster.dask_executor` as for ``softplc replay``), a few records in
flight per worker (:func:`identification.audit.run.map_bounded`). A LocalCluster reads the
files itself; a remote cluster gets each record's bytes as it is submitted. A record that
cannot be read gives verdict ``error`` with its reason, never stops the others.

Exit codes: 0 the audit was written; 2 bad options, or a record could not be read (the
others are audited and written all the same).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from ..cli import check_output_path, error, result_names
from ..errors import LogError, check_log_path

DESCRIPTION = """\
Audit closed-loop historian records (time, setpoint SP, measurement PV, controller
output CV in %): per loop a verdict (ok, aggressive, sluggish, stiction, saturated,
disturbance, insufficient) with its reason and the indices behind it, a suggested PI
("retune: K, Ti") where setpoint steps identify the process through the PI in use, or
which loops to autotune with the relay experiment.

The PI is u = K (e + (1/Ti) integral of e dt), K in CV % per PV unit, Ti in s; given with
--K/--Ti or regressed from the record.  Columns are found by name (time/t/timestamp,
SP/setpoint, PV, CV/OP/OUT/MV, tag names such as TIC-204.PV) in any order, or mapped.
Historian exports: a preamble before the header (or --skip-rows N), a units row, trailer
lines, US dates with AM/PM, minute stamps, thousands separators, epoch seconds."""

EPILOG = """\
examples:
  softplc audit plant/*.csv --json audit.json --out audit/
  softplc audit TIC-204.csv --json a.json --K 1.2 --Ti 85 --cv-limits 0,100
  softplc audit plant/*.csv --json audit.json --dask tcp://10.0.0.5:8786

outputs: OUT (JSON, schema identification/audit/audit.schema.json); with --out DIR:
DIR/ranking.csv and DIR/index.html (the loops to act on, most urgent first, with
DIR/verdicts.png) and DIR/trends/<loop>.png (SP, PV, CV with the detected episodes)

exit codes: 0 written; 2 bad option or a record that could not be read (named; the
others are audited and written)"""


def _limits(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI: {text!r}") from None
    if not lo < hi:
        raise argparse.ArgumentTypeError(f"LO must be below HI: {text!r}")
    return lo, hi


def add_audit_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = DESCRIPTION
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("log", nargs="+", metavar="LOG", help="closed-loop record (.csv)")
    parser.add_argument("--json", required=True, metavar="OUT",
                        help="write the audit JSON here")
    parser.add_argument("--out", metavar="DIR",
                        help="also write ranking.csv, index.html and trends/ here")
    cols = parser.add_argument_group("columns and format")
    for name, what in (("t", "time"), ("sp", "setpoint"), ("pv", "measurement"),
                       ("cv", "controller output")):
        cols.add_argument(f"--{name}", metavar="COL", help=f"{what} column (name)")
    cols.add_argument("--skip-rows", type=int, metavar="N",
                      help="lines before the header (default: a preamble is detected)")
    cols.add_argument("--time-unit", choices=("s", "ms", "us", "min", "h"),
                      help="unit of a numeric time column (default: the header's, else s)")
    loop = parser.add_argument_group("the loop")
    loop.add_argument("--cv-limits", type=_limits, default=(0.0, 100.0), metavar="LO,HI",
                      help="the CV's limits in %% (default 0,100)")
    loop.add_argument("--K", type=float, help="PI gain in use, CV %% per PV unit")
    loop.add_argument("--Ti", type=float, help="PI integral time in use, s")
    many = parser.add_argument_group("many records")
    many.add_argument("--jobs", type=int, metavar="N",
                      help="worker processes (default: the number of cores)")
    many.add_argument("--dask", metavar="ADDRESS",
                      help="audit on a Dask cluster: its scheduler's address or 'local'")


def _problem(args: argparse.Namespace) -> str | None:
    if (args.K is None) != (args.Ti is None):
        return "--K and --Ti go together"
    if args.Ti is not None and not args.Ti > 0:
        return f"--Ti must be > 0, got {args.Ti}"
    if args.K is not None and args.K == 0:
        return "--K must not be 0"
    if args.jobs is not None and args.jobs < 1:
        return f"--jobs must be >= 1, got {args.jobs}"
    if args.skip_rows is not None and args.skip_rows < 0:
        return f"--skip-rows must be >= 0, got {args.skip_rows}"
    problem = check_output_path("--json", args.json)
    if problem:
        return problem
    if args.out and os.path.exists(args.out) and not os.path.isdir(args.out):
        return f"--out {args.out}: exists and is not a directory"
    if len(set(map(os.path.abspath, args.log))) != len(args.log):
        return "a record is given twice"
    return None


def audit_job(item: dict[str, Any], **options: Any) -> dict[str, Any]:
    """One record on any worker, never raising: ``{"ok", "loop", "trend", "cpu"}`` or an
    error (``cpu``: the CPU seconds of the job's thread in its worker).

    ``item``: ``{"name", "path"}`` (local) or ``{"name", "data"}`` (bytes, for a cluster);
    ``options``: read options, ``cv_limits``, ``K``, ``Ti``, ``trend`` (render the PNG)."""
    import io
    import tempfile
    import time

    start = time.thread_time()

    from .record import read_record
    from .verdict import audit_loop

    read = options.get("read") or {}
    tmp = None
    try:
        path = item.get("path")
        if path is None:
            tmp = tempfile.TemporaryDirectory()
            path = os.path.join(tmp.name, Path(item["name"]).name)
            Path(path).write_bytes(item["data"])
        rec = read_record(path, **read)
        loop = audit_loop(rec.t, rec.sp, rec.pv, rec.cv, cv_limits=options["cv_limits"],
                          K=options.get("K"), Ti=options.get("Ti"))
        loop = {"file": item["name"], **loop, "meta": rec.meta}
        trend = None
        if options.get("trend"):
            from .report import trend_figure

            buf = io.BytesIO()
            trend_figure(buf, rec, loop)  # type: ignore[arg-type]
            trend = buf.getvalue()
        return {"ok": True, "loop": loop, "trend": trend, "cpu": time.thread_time() - start}
    except LogError as exc:
        return {"ok": False, "error": str(exc).replace(str(path), item["name"])}
    except Exception as exc:  # noqa: BLE001 - one bad record never stops the audit
        return {"ok": False, "error": f"{item['name']}: {type(exc).__name__}: {exc}"}
    finally:
        if tmp is not None:
            tmp.cleanup()


IN_FLIGHT_PER_WORKER = 4
"""Records submitted ahead per local worker (each worker always has the next at hand)."""
IN_FLIGHT_REMOTE = 64
"""Records (their bytes) in flight to a remote Dask cluster at a time."""
WORKER_SETTINGS = {"distributed.worker.profile.enabled": False,
                   "distributed.admin.tick.interval": "1s",
                   "distributed.admin.system-monitor.interval": "5s",
                   "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
"""Dask settings for a LocalCluster's workers. Their statistical profiler (a stack sample
every 10 ms), event-loop tick (20 ms) and system monitor (0.5 s) take the GIL from the
audit's job. Dask's default ``MALLOC_TRIM_THRESHOLD_=65536`` makes glibc map and unmap
every day-long array (and fault its pages in again): a record's audit took twice the CPU
with it (the audit frees its arrays itself; memory stays bounded by one record)."""


def _with_bytes(item: dict[str, Any]) -> dict[str, Any]:
    return {"name": item["name"], "data": Path(item["path"]).read_bytes()}


def audit_records(logs: list[str], options: dict[str, Any], *, jobs: int | None = None,
                  dask: str | None = None) -> list[dict[str, Any]]:
    """:func:`audit_job` of every record, the replies in input order (see the module doc);
    raises :class:`identification.cluster.DaskUnavailable` for an unusable ``dask``."""
    items = [{"name": log, "path": log} for log in logs]
    from .run import local_pool, map_bounded

    if dask:
        import contextlib

        from ..cluster import dask_executor

        try:  # distributed first: its defaults, which the settings override and restore
            import distributed  # noqa: F401
            from dask import config as dask_config
            quiet: Any = dask_config.set(WORKER_SETTINGS)
        except ImportError:  # dask_executor says what is missing
            quiet = contextlib.nullcontext()
        with quiet, dask_executor(dask, jobs) as executor:
            assert executor is not None
            if dask == "local":
                return map_bounded(audit_job, items, executor, len(items), **options)
            return map_bounded(audit_job, items, executor, IN_FLIGHT_REMOTE,
                               prepare=_with_bytes, **options)
    if len(items) == 1:
        return [audit_job(items[0], **options)]
    workers = min(jobs or os.cpu_count() or 1, len(items))
    with local_pool(workers) as pool:
        return map_bounded(audit_job, items, pool, IN_FLIGHT_PER_WORKER * workers, **options)


def audit_main(args: argparse.Namespace) -> int:
    """Audit the records, write the JSON (and --out's files); 0, or 2 (see module doc)."""
    problem = _problem(args)
    if problem:
        error(problem, "audit")
        return 2
    bad = []
    for log in args.log:
        try:
            check_log_path(log)
        except LogError as exc:
            bad.append(str(exc))
    if bad:
        for text in bad:
            error(text, "audit")
        return 2
    from ..cluster import DaskUnavailable
    from ..fileio import write_json
    from . import report
    from .verdict import thresholds_dict

    read = {k: getattr(args, k) for k in ("t", "sp", "pv", "cv", "skip_rows", "time_unit")
            if getattr(args, k, None) is not None}
    options = {"read": read, "cv_limits": args.cv_limits, "K": args.K, "Ti": args.Ti,
               "trend": bool(args.out)}
    try:
        replies = audit_records(args.log, options, jobs=args.jobs, dask=args.dask)
    except DaskUnavailable as exc:
        error(f"--dask: {exc}", "audit")
        return 2
    failed = _write(args, replies, report, write_json, thresholds_dict())
    for text in failed:
        error(text, "audit")
    return 2 if failed else 0


def _write(args: argparse.Namespace, replies: list[dict[str, Any]], report: Any,
           write_json: Any, thresholds: dict[str, Any]) -> list[str]:
    """The JSON, and with --out the trends, ranking.csv, verdicts.png and index.html;
    prints the summary; returns the errors of the records that failed."""
    loops: list[dict[str, Any]] = []
    trends: dict[str, str] = {}
    failed: list[str] = []
    out = Path(args.out) if args.out else None
    if out:
        (out / "trends").mkdir(parents=True, exist_ok=True)
    for log, name, reply in zip(args.log, result_names(args.log), replies, strict=True):
        if not reply.get("ok"):
            failed.append(str(reply.get("error")))
            loops.append({"file": log, "verdict": "error", "reason": str(reply.get("error")),
                          "indices": {}, "model": None, "suggested": None})
            continue
        loops.append(reply["loop"])
        if out and reply.get("trend"):
            (out / "trends" / f"{name}.png").write_bytes(reply["trend"])
            trends[log] = f"trends/{name}.png"
    doc = report.document(loops, thresholds)
    write_json(args.json, doc, indent=1)
    rows = report.ranking(doc["loops"])
    if out:
        report.write_table(out / "ranking.csv", rows)
        report.verdict_figure(out / "verdicts.png", doc)
        report.write_html(out / "index.html", doc, rows, "verdicts.png", trends)
    _print(doc, rows)
    return failed


def _print(doc: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    counts = ", ".join(f"{v} {k}" for k, v in sorted(doc["summary"]["verdicts"].items()))
    print(f"{doc['summary']['loops']} loop(s): {counts}")
    for r in rows:
        print(f"{r['rank']:3d}. {r['file']}: {r['verdict']}: {r['reason']}")
        if r["action"]:
            print(f"     -> {r['action']}")


__all__ = ["DESCRIPTION", "EPILOG", "add_audit_arguments", "audit_job", "audit_records",
           "audit_main"]
