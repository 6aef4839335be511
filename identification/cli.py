"""Command-line entry points: ``softplc replay LOG ...`` and ``softplc worker --spool DIR``.

The runtime's ``plc_runtime/apps/cli.py`` registers them with :func:`add_replay_arguments` /
:func:`replay_main` and :func:`add_worker_arguments` / :func:`worker_main`;
``python -m identification`` runs the same without the runtime.

Exit codes: 0 success, 2 bad input (unreadable/invalid log, bad option values): the error
names the file and the problem, and no result file is written.

Several logs (``softplc replay LOG... --out DIR [--dask ADDRESS|local] [--jobs N]``): each
is identified by :func:`identification.worker.replay_job` on a local process pool or a Dask
cluster (:mod:`identification.cluster`, imported only then), its result written to
``DIR/<name>.json`` as ``--json`` writes one, the summary to ``DIR/summary.json`` and the
console; a failing log is reported and the others are still written (exit 2 if any failed).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Any

from .errors import LogError, check_log_path

if TYPE_CHECKING:  # the typed result is imported where a result is read, not at start-up
    from .result import IdentifyResult, Tuning

# The model kinds (the same tuple as ``identification.models.KINDS``, checked by a test):
# kept here so that parsing the arguments and reporting a bad path import no numpy/scipy.
KINDS = ("fotd", "sotd", "soztd", "toztd")


def _coeffs(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers: {text!r}") from None
    if not vals:
        raise argparse.ArgumentTypeError("empty coefficient list")
    return vals


def _models(text: str) -> tuple[str, ...]:
    kinds = tuple(k.strip().lower() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(f"unknown models {bad} (known: {','.join(KINDS)})")
    return kinds


REPLAY_DESCRIPTION = """\
Identify FOTD, SOTD, SOZTD and TOZTD (third order with a zero) models from a recorded
experiment log and suggest PI/PID tunings (AMIGO, MIGO).  The log is a CSV file or trend
export (columns for time, the controller output u and the measured y), or a CAN log
(.blf, .asc, .csv of python-can) written by an autotune session.

The importer recognises common column names (t/time/timestamp, u/cv/mv/op, y/pv, tag
names like TIC101.PV), units in the header ("t [ms]"), the separators , ; tab |, decimal
commas and ISO 8601 timestamps.  A log with a gap (more than 5 sampling intervals without
a sample) is refused with its position; --longest-segment uses its longest clean part.
A record that says its experiment aborted or did not finish (the CAN log's END event,
the CSV's meta sidecar), or whose measurement holds one value longer than its own noise
allows (a frozen sensor or I/O module), is refused (exit 2) with the reason and the
position; so is a result whose suggested tuning has the wrong sign or comes from a fit
below 50 %.  --accept-flagged identifies and writes it anyway, its flags in the result;
--allow-incomplete accepts only a record that was cut short (reads what is there).

Several logs (a plant's worth of loops) are identified in parallel with --out DIR, on a
local process pool or a Dask cluster (--dask ADDRESS|local)."""

REPLAY_EPILOG = """\
examples:
  softplc replay out/experiment.csv
  softplc replay loops/*/experiment.blf --out results/            # many logs, local pool
  softplc replay loops/*/experiment.blf --out results/ --dask tcp://10.0.0.5:8786
  softplc replay trend.csv --t Timestamp --u FIC101.OP --y FIC101.PV --json r.json
  softplc replay plc_export.csv --time-unit ms --plot fit.png
  softplc replay out/experiment.blf --dbc configs/softplc.dbc

exit codes: 0 result printed (and written); 2 bad input: unreadable or suspicious log
(an aborted or incomplete experiment, held samples), bad option, or a flagged result
(the reason is printed, no result file is written);
several logs: 2 when any log failed (each named; the others' results are written)"""


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = REPLAY_DESCRIPTION
    parser.epilog = REPLAY_EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("log", nargs="+", metavar="LOG",
                        help="experiment log: .csv (time, u, y columns) or a CAN log "
                             "(.blf, .asc, python-can .csv); several: see 'many logs'")
    cols = parser.add_argument_group("log columns and format (CSV)")
    cols.add_argument("--t", metavar="COL", help="time column: header name or 1-based number")
    cols.add_argument("--u", metavar="COL", help="controller output column (name or number)")
    cols.add_argument("--y", metavar="COL", help="measured process value column (name or number)")
    cols.add_argument("--time-unit", choices=("s", "ms", "us", "min", "h"),
                      help="unit of a numeric time column (default: the header's, else s)")
    cols.add_argument("--sep", choices=(",", ";", "tab", "|"),
                      help="field separator (default: detected)")
    cols.add_argument("--decimal", choices=(".", ","), help="decimal mark (default: detected)")
    cols.add_argument("--longest-segment", action="store_true",
                      help="a log with gaps: identify from its longest clean segment "
                           "(reported) instead of refusing it")
    parser.add_argument("--models", type=_models, default=KINDS,
                        help="comma-separated subset of fotd,sotd,soztd,toztd (toztd: third "
                             "order with a zero; default: all)")
    parser.add_argument("--direction", choices=("direct", "reverse"), default="direct",
                        help="the loop's action: direct (u up -> y up, default) or reverse; "
                             "a tuning of the other sign is flagged")
    parser.add_argument("--accept-flagged", action="store_true",
                        help="identify a flagged record (aborted, incomplete, held samples) "
                             "and write a flagged result (exit 0), flags included, instead "
                             "of refusing them")
    parser.add_argument("--json", metavar="OUT.json", help="write the result JSON here (atomic)")
    parser.add_argument("--plot", metavar="OUT.png", help="write the fit/Bode figure here")
    truth = parser.add_argument_group("true process (simulations: adds the nu-gap)")
    truth.add_argument("--true-num", type=_coeffs, metavar="B",
                       help="numerator, descending powers of s, e.g. 1")
    truth.add_argument("--true-den", type=_coeffs, metavar="A",
                       help="denominator, e.g. 40000,400,1")
    truth.add_argument("--true-delay", type=float, default=0.0, metavar="L",
                       help="delay in seconds (default 0)")
    can = parser.add_argument_group("CAN logs")
    can.add_argument("--dbc", help="DBC file for CAN logs (default: the shipped softplc.dbc)")
    can.add_argument("--allow-incomplete", action="store_true",
                     help="identify an experiment that was cut short (no END event, or "
                          "meta done false): the part that is there; other flags still "
                          "refuse")
    parser.add_argument("--no-bode", action="store_true", help="leave Bode data out of JSON")
    many = parser.add_argument_group(
        "many logs (a plant's worth of loops)",
        "Several LOGs are identified in parallel: each result goes to OUT/<log name>.json "
        "(as --json writes one), the table of all to OUT/summary.json and the console; a "
        "log that fails is reported and never stops the others (exit 2 if any failed).")
    many.add_argument("--out", metavar="DIR",
                      help="directory for the results of several logs (created if needed)")
    many.add_argument("--dask", metavar="ADDRESS",
                      help="identify on a Dask cluster: the scheduler's address (e.g. "
                           "tcp://10.0.0.5:8786) or 'local' for a LocalCluster of --jobs "
                           "workers here (needs the 'dask' extra); the logs' bytes are "
                           "shipped, the workers need not see these files")
    many.add_argument("--jobs", type=int, metavar="N",
                      help="worker processes of the local pool or of --dask local "
                           "(default: the number of cores)")


PROG = "softplc"


def error(message: str, command: str = "") -> None:
    """The one error format of every command: ``softplc[ COMMAND]: error: MESSAGE``."""
    where = f"{PROG} {command}".strip()
    print(f"{where}: error: {message}", file=sys.stderr)


def check_output_path(option: str, path: str) -> str | None:
    """Why ``path`` cannot be written as an output file (None: it can), before any work."""
    target = os.path.abspath(path)
    parent = os.path.dirname(target)
    if os.path.isdir(target):
        return f"{option} {path}: is a directory (give a file name)"
    if not os.path.isdir(parent):
        return f"{option} {path}: directory does not exist ({parent})"
    if not os.access(parent, os.W_OK):
        return f"{option} {path}: directory {parent} is not writable"
    return None


def _fmt_tuning(t: Tuning | None) -> str:
    if t is None:
        return "infeasible"
    s = f"K={t.K:.4g} Ti={t.Ti:.4g} s"
    if t.Td:
        s += f" Td={t.Td:.4g} s"
    ms = "-" if t.Ms is None else f"{t.Ms:.2f}"
    return s + f" b={t.b:g} Ms(model)={ms}"


def format_table(result: dict[str, Any] | IdentifyResult) -> str:
    """The human-readable report of a result: experiment, models as K/T/L, tunings."""
    from .report import flag_lines, model_table, tuning_line
    from .result import as_result

    answer = as_result(result)
    ex = answer.record
    sig = ex.noise_sigma
    units = answer.units
    y_unit = f" {units['y']}" if sig is not None and units.get("y") not in (None, "1") else ""
    lines = [f"experiment: {ex.samples} samples, h = {ex.h:.4g} s, duration "
             f"{ex.duration:.4g} s, noise sigma "
             f"{'n/a' if sig is None else format(sig, '.3g')}"
             f"{y_unit}"
             f"{' (resampled to a uniform grid)' if ex.resampled else ''}"]
    if ex.missing_samples:
        lines.append(f"  {ex.missing_samples} sample(s) missing on the time grid")
    seg = ex.segment
    if seg:
        lines.append(f"  segment: samples {seg['start_sample']}..{seg['stop_sample'] - 1} of "
                     f"{seg['of_samples']} (t = {seg['t_start']:.6g} to {seg['t_end']:.6g} s): "
                     f"{seg['reason']}")
    lines += model_table(answer)
    lines.append("")
    lines.append("tunings (Ms(model): predicted maximum sensitivity on the identified model):")
    for kind, m in answer.models.items():
        for name, t in m.rules.items():
            lines.append(f"  {kind:6} {name:10} {_fmt_tuning(t)}")
    tun = answer.tuning
    pi, pid = (tun.pi, tun.pid) if tun is not None else (None, None)
    flagged = bool(answer.flags)
    lines.append(f"best model: {answer.best}  ->  PI {_fmt_tuning(pi)};  "
                 f"PID {_fmt_tuning(pid)}{'   [FLAGGED, see below]' if flagged else ''}")
    tline = tuning_line(answer.certainty.tuning if answer.certainty is not None else None)
    if tline:
        lines.append(tline)
    lines += [f"flag: {f}" for f in flag_lines(answer)]
    return "\n".join(lines)


def _true_model(args: argparse.Namespace) -> tuple[Any, str | None]:
    if (args.true_num is None) != (args.true_den is None):
        return None, "--true-num and --true-den go together"
    if args.true_den is None:
        return None, None
    import numpy as np

    problem = None
    if not np.all(np.isfinite(args.true_num + args.true_den)):
        problem = "--true-num/--true-den: coefficients must be finite"
    elif args.true_den[0] == 0:
        problem = "--true-den: leading coefficient must be non-zero"
    elif len(np.trim_zeros(args.true_num, "f")) > len(args.true_den):
        problem = "--true-num: improper true model (numerator degree > denominator degree)"
    elif not (np.isfinite(args.true_delay) and args.true_delay >= 0):
        problem = f"--true-delay must be finite and >= 0, got {args.true_delay!r}"
    return (args.true_num, args.true_den, args.true_delay), problem


def accepted_flags(args: argparse.Namespace) -> frozenset[str]:
    """The record and result flags the user accepts: all with --accept-flagged,
    ``record_incomplete`` with --allow-incomplete, none otherwise."""
    if getattr(args, "accept_flagged", False):
        return frozenset({"*"})
    if getattr(args, "allow_incomplete", False):
        return frozenset({"record_incomplete"})
    return frozenset()


def refused_flags(result: dict[str, Any] | IdentifyResult,
                  accepted: frozenset[str]) -> list[dict[str, Any]]:
    """The result's flags that are not accepted (each refuses the result)."""
    from .result import as_result

    if "*" in accepted:
        return []
    return [dict(f.raw) for f in as_result(result).flags if f.code not in accepted]


def _read_options(args: argparse.Namespace) -> dict[str, Any]:
    """The reader's options from the command line (CSV columns and format, CAN)."""
    options: dict[str, Any] = {"dbc": args.dbc} if getattr(args, "dbc", None) else {}
    for key in ("t", "u", "y", "time_unit", "decimal"):
        if getattr(args, key, None):
            options[key] = getattr(args, key)
    if getattr(args, "sep", None):
        options["sep"] = "\t" if args.sep == "tab" else args.sep
    return options


def replay_main(args: argparse.Namespace) -> int:
    """Identify a log, print the table, write JSON/plot; 0 or 2 (bad input, flagged).

    Several logs (or ``--out``/``--dask``): :func:`replay_many_main`. The arguments and the
    log's path are checked before the identification modules (numpy, scipy, the CAN
    libraries) are imported: a typo is reported at once, in a few tens of ms.
    """
    logs = [args.log] if isinstance(args.log, str) else list(args.log)
    true_model, problem = _true_model(args)
    if problem:
        error(problem, "replay")
        return 2
    if len(logs) > 1 or getattr(args, "out", None) or getattr(args, "dask", None):
        return replay_many_main(args, logs, true_model)
    log = logs[0]
    for opt in ("json", "plot"):  # fail before the work, and never with a traceback
        out = getattr(args, opt, None)
        problem = check_output_path(f"--{opt}", out) if out else None
        if problem:
            error(problem, "replay")
            return 2
    try:
        check_log_path(log)
    except LogError as exc:
        error(str(exc), "replay")
        return 2
    import numpy as np

    from .identify import write_result
    from .worker import replay_log

    accepted = accepted_flags(args)
    try:
        ident, result = replay_log(
            log, read_options=_read_options(args),
            longest_segment=getattr(args, "longest_segment", False), models=args.models,
            true_model=true_model, with_bode=not getattr(args, "no_bode", False),
            direction=getattr(args, "direction", "direct"), accept=accepted)
    except LogError as exc:
        error(str(exc), "replay")
        return 2
    except (ArithmeticError, np.linalg.LinAlgError, ValueError) as exc:
        # numbers no model can be fitted to (a degenerate time base, no usable response):
        # still bad input, not a crash
        error(f"{log}: identification failed ({type(exc).__name__}: {exc})", "replay")
        return 2
    from .result import IdentifyResult

    answer = IdentifyResult.from_dict(result)
    print(format_table(answer))
    refused = refused_flags(answer, accepted)
    if refused:
        error(f"{log}: result refused: "
              + "; ".join(f["message"] for f in refused)
              + " (--accept-flagged writes it anyway)", "replay")
        return 2
    if args.json:
        write_result(args.json, result)
        print(f"result written to {args.json}")
    if args.plot:
        from .plot import plot_identification

        plot_identification(ident, args.plot)
        print(f"figure written to {args.plot}")
    return 0


# --- many logs ------------------------------------------------------------------------------
def result_names(logs: list[str]) -> list[str]:
    """A distinct file stem per log: its own stem, or ``<folder>-<stem>`` when two logs share
    one (loop1/experiment.blf, loop2/experiment.blf), or ``<stem>-<k>`` when that is not
    enough."""
    from pathlib import Path

    stems = [Path(p).stem for p in logs]
    names = [f"{Path(p).parent.name}-{st}" if stems.count(st) > 1 and Path(p).parent.name
             else st for p, st in zip(logs, stems, strict=True)]
    seen: dict[str, int] = {}
    out = []
    for name in names:
        k = seen.get(name, 0)
        seen[name] = k + 1
        out.append(name if names.count(name) == 1 else f"{name}-{k + 1}")
    return out


def _many_problem(args: argparse.Namespace, logs: list[str]) -> str | None:
    """Why the many-log options cannot work (None: they can), before any work."""
    for opt in ("json", "plot"):
        if getattr(args, opt, None):
            return (f"--{opt} takes one log; several logs write their results to --out DIR "
                    f"(OUT/<log name>.json)")
    out = getattr(args, "out", None)
    if not out:
        return "several logs need --out DIR (one result file per log and summary.json)"
    target = os.path.abspath(out)
    if os.path.exists(target) and not os.path.isdir(target):
        return f"--out {out}: exists and is not a directory"
    parent = target
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.access(parent, os.W_OK):
        return f"--out {out}: {parent} is not writable"
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        return f"--jobs must be >= 1, got {jobs}"
    if len(set(map(os.path.abspath, logs))) != len(logs):
        return "a log is given twice"
    return None


SUMMARY_COLUMNS = ("log", "status", "samples", "best", "fit %", "nu-gap bound", "PI K",
                   "PI Ti [s]", "result")


def summary_row(log: str, name: str, reply: dict[str, Any],
                accept_flagged: bool | frozenset[str]) -> dict[str, Any]:
    """One log's line of the summary: ok / refused (flagged) / error, and the figures."""
    row: dict[str, Any] = {"log": log, "status": "error", "result": None}
    if not reply.get("ok"):
        row["error"] = " ".join(str(reply.get("error") or "unknown error").split())
        return row
    from .result import as_result

    answer = as_result(reply["result"])
    model = answer.best_model
    pi = answer.tuning.pi if answer.tuning is not None else None
    cert = answer.certainty
    row.update(status="ok", samples=answer.record.samples, best=answer.best,
               fit_percent=model.fit_percent if model is not None else None,
               nugap_bound=cert.nugap_bound if cert is not None else None,
               certain=cert.certain if cert is not None else None,
               pi_K=pi.K if pi is not None else None, pi_Ti=pi.Ti if pi is not None else None,
               result=f"{name}.json")
    flags = answer.flags
    accepted = (accept_flagged if isinstance(accept_flagged, frozenset)
                else frozenset({"*"}) if accept_flagged else frozenset())
    if flags:
        row["flags"] = [f.message for f in flags]
        refused = refused_flags(answer, accepted)
        if refused:
            row.update(status="refused", result=None,
                       error="result refused: " + "; ".join(f.get("message", "")
                                                            for f in refused)
                             + " (--accept-flagged writes it anyway)")
    return row


def format_summary(rows: list[dict[str, Any]]) -> str:
    """The summary table of many logs (one line each; errors after the table)."""
    def num(v: Any, fmt: str) -> str:
        return format(v, fmt) if isinstance(v, (int, float)) and not isinstance(v, bool) \
            else "-"

    width = max([len(r["log"]) for r in rows] + [3])
    lines = [f"{'log':{width}}  {'status':8} {'samples':>7} {'best':6} {'fit %':>6} "
             f"{'ν-gap bd':>8} {'PI K':>10} {'PI Ti [s]':>10}  result"]
    for r in rows:
        lines.append(f"{r['log']:{width}}  {r['status']:8} {num(r.get('samples'), 'd'):>7} "
                     f"{str(r.get('best') or '-'):6} {num(r.get('fit_percent'), '.1f'):>6} "
                     f"{num(r.get('nugap_bound'), '.3g'):>8} {num(r.get('pi_K'), '.4g'):>10} "
                     f"{num(r.get('pi_Ti'), '.4g'):>10}  {r.get('result') or '-'}")
    ok = sum(r["status"] == "ok" for r in rows)
    lines.append(f"{ok} of {len(rows)} log(s) identified"
                 + (f", {len(rows) - ok} not (see the errors)" if ok < len(rows) else ""))
    return "\n".join(lines)


def replay_many_main(args: argparse.Namespace, logs: list[str], true_model: Any) -> int:
    """Identify several logs on a local pool or a Dask cluster (``--dask``); 0, or 2 if a
    log failed (the others are written all the same) or an option is bad."""
    problem = _many_problem(args, logs)
    if problem:
        error(problem, "replay")
        return 2
    bad = []
    for log in logs:
        try:
            check_log_path(log)
        except LogError as exc:
            bad.append(str(exc))
    if bad:  # a typo in a list of logs: reported at once, before a cluster is started
        for text in bad:
            error(text, "replay")
        return 2
    from .cluster import DaskUnavailable, dask_executor

    options: dict[str, Any] = {
        "read_options": {k: v for k, v in _read_options(args).items() if k != "dbc"},
        "longest_segment": getattr(args, "longest_segment", False),
        "models": tuple(args.models), "true_model": true_model,
        "with_bode": not getattr(args, "no_bode", False),
        "direction": getattr(args, "direction", "direct"),
        "accept": tuple(sorted(accepted_flags(args)))}
    from .worker import map_jobs, pack_log, replay_job

    names = result_names(logs)
    try:
        items = [pack_log(log, getattr(args, "dbc", None)) for log in logs]
    except OSError as exc:
        error(f"cannot read a log: {exc}", "replay")
        return 2
    jobs = getattr(args, "jobs", None)
    try:
        with dask_executor(getattr(args, "dask", None), jobs) as executor:
            replies = map_jobs(replay_job, items, executor, max_workers=jobs, **options)
    except DaskUnavailable as exc:
        error(f"--dask: {exc}", "replay")
        return 2
    return _write_many(args, logs, names, replies)


def _write_many(args: argparse.Namespace, logs: list[str], names: list[str],
                replies: list[dict[str, Any]]) -> int:
    """Each good result to OUT/<name>.json, the summary to OUT/summary.json and stdout."""
    from pathlib import Path

    from .fileio import write_json
    from .identify import write_result

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    accept = accepted_flags(args)
    rows = []
    for log, name, reply in zip(logs, names, replies, strict=True):
        row = summary_row(log, name, reply, accept)
        if row["result"]:
            write_result(out / row["result"], reply["result"])
        rows.append(row)
    write_json(out / "summary.json", {"logs": rows, "dask": getattr(args, "dask", None)},
               indent=2)
    print(format_summary(rows))
    print(f"results in {out}: summary.json and {sum(bool(r['result']) for r in rows)} "
          "result file(s)")
    for r in rows:
        if r["status"] != "ok":
            error(r["error"] if r["error"].startswith(r["log"]) else
                  f"{r['log']}: {r['error']}", "replay")
    return 0 if all(r["status"] == "ok" for r in rows) else 2


def add_worker_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Serve identification jobs from a spool directory: an autotune session (or any\n"
        "program) drops an experiment into DIR/in, the worker identifies it and writes the\n"
        "result to DIR/out.  Runs until SIGTERM/Ctrl-C, or until the inbox is empty (--once).")
    parser.epilog = ("examples:\n  softplc worker --spool /var/spool/softplc\n"
                     "  softplc worker --spool out/spool --once\n\n"
                     "exit codes: 0 stopped normally; 2 bad option")
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--spool", required=True, metavar="DIR",
                        help="spool directory (DIR/in, DIR/work, DIR/out)")
    parser.add_argument("--once", action="store_true",
                        help="process the jobs waiting in DIR/in and exit")
    parser.add_argument("--poll", type=float, default=0.2, metavar="S",
                        help="inbox polling interval in seconds (default 0.2)")
    parser.add_argument("--result-ttl", type=float, default=7 * 86400.0, metavar="S",
                        help="delete results in DIR/out older than S seconds (default 7 "
                             "days; the runtime deletes a result once it has read it)")


def _report_each_job(worker: Any) -> None:
    """One line per job on stdout: its id, ok or the error, the best model, the time."""
    import time

    handle = worker.handle

    def reporting(job: Any) -> dict[str, Any]:
        t0 = time.monotonic()
        reply = handle(job)
        took = time.monotonic() - t0
        if reply.get("ok"):
            text = _ok_line(reply.get("result"))
        else:
            text = f"error: {reply.get('error')}"
        print(f"worker: job {reply.get('id')}: {text} ({took:.1f} s)", flush=True)
        return reply

    worker.handle = reporting


def _ok_line(result: Any) -> str:
    """A served job's line: ``ok, best model KIND`` (``ok`` when the result names none)."""
    from .result import IdentifyResult, ResultError

    try:
        best = IdentifyResult.from_dict(result).best
    except ResultError:  # the console line only; the reply itself is written as it is
        best = None
    return f"ok, best model {best}" if best else "ok"


def worker_main(args: argparse.Namespace) -> int:
    """Serve the spool directory until SIGTERM/SIGINT (or until empty with --once)."""
    from .worker import SpoolWorker

    if os.path.exists(args.spool) and not os.path.isdir(args.spool):
        error(f"--spool {args.spool}: not a directory", "worker")
        return 2
    if not args.result_ttl > 0:
        error(f"--result-ttl must be > 0, got {args.result_ttl}", "worker")
        return 2
    worker = SpoolWorker(args.spool, poll=args.poll, result_ttl=args.result_ttl)
    _report_each_job(worker)
    worker.install_signal_handlers()
    n = worker.run(once=args.once)
    print(f"worker stopped after {n} job(s)", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m identification LOG ...`` or ``python -m identification worker ...``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "worker":
        p = argparse.ArgumentParser(prog="python -m identification worker")
        add_worker_arguments(p)
        return worker_main(p.parse_args(argv[1:]))
    if argv and argv[0] == "replay":
        argv = argv[1:]
    p = argparse.ArgumentParser(prog="python -m identification",
                                description="identify FOTD/SOTD/SOZTD/TOZTD models from a log")
    add_replay_arguments(p)
    return replay_main(p.parse_args(argv))


__all__ = ["REPLAY_DESCRIPTION", "REPLAY_EPILOG", "add_replay_arguments", "PROG", "error",
           "check_output_path", "accepted_flags", "refused_flags", "format_table",
           "replay_main", "replay_many_main", "result_names", "summary_row", "format_summary",
           "add_worker_arguments", "worker_main", "main"]
