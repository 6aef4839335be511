"""Command-line entry points: ``softplc replay LOG ...`` and ``softplc worker --spool DIR``.

The runtime's ``plc_runtime/apps/cli.py`` registers them with :func:`add_replay_arguments` /
:func:`replay_main` and :func:`add_worker_arguments` / :func:`worker_main`;
``python -m identification`` runs the same without the runtime.

Exit codes: 0 success, 2 bad input (unreadable/invalid log, bad option values): the error
names the file and the problem, and no result file is written.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

import numpy as np

from .errors import LogError
from .models import KINDS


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


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", help="experiment log (.csv with t,u,y columns, or a CAN log)")
    parser.add_argument("--models", type=_models, default=KINDS,
                        help="comma-separated subset of fotd,sotd,soztd (default: all)")
    parser.add_argument("--json", metavar="OUT", help="write the result JSON here (atomic)")
    parser.add_argument("--plot", metavar="OUT.png", help="write the fit/Bode figure here")
    parser.add_argument("--true-num", type=_coeffs, metavar="B",
                        help="true process numerator, descending powers of s, e.g. 1")
    parser.add_argument("--true-den", type=_coeffs, metavar="A",
                        help="true process denominator, e.g. 40000,400,1")
    parser.add_argument("--true-delay", type=float, default=0.0, metavar="L",
                        help="true process delay in seconds (default 0)")
    parser.add_argument("--dbc", help="DBC file for CAN logs (passed to the CAN reader)")
    parser.add_argument("--allow-incomplete", action="store_true",
                        help="CAN logs: read an experiment without its END event")
    parser.add_argument("--no-bode", action="store_true", help="leave Bode data out of JSON")


def _fmt_poly(p) -> str:
    return "[" + ", ".join(f"{c:.5g}" for c in p) + "]"


def _fmt_tuning(t: dict[str, Any] | None) -> str:
    if not t:
        return "infeasible"
    s = f"K={t['K']:.4g} Ti={t['Ti']:.4g}"
    if t.get("Td"):
        s += f" Td={t['Td']:.4g}"
    return s + f" b={t.get('b', 1):g} Ms={t['Ms']:.2f}"


def format_table(result: dict[str, Any]) -> str:
    """The human-readable report of a result dict."""
    lines = []
    ex = result["experiment"]
    sig = ex.get("noise_sigma")
    lines.append(f"experiment: {ex['samples']} samples, h = {ex['h']:.4g} s, duration "
                 f"{ex['duration']:.4g} s, noise sigma "
                 f"{'n/a' if sig is None else format(sig, '.3g')}"
                 f"{' (resampled to a uniform grid)' if ex.get('resampled') else ''}")
    has_true = any("nugap" in m for m in result["models"].values())
    head = f"{'model':6} {'num':>26} {'den':>34} {'L [s]':>9} {'MSE':>10} {'fit %':>7}"
    if has_true:
        head += f" {'nu-gap':>7} {'Vinn.':>6}"
    lines += [head, "-" * len(head)]
    for kind, m in result["models"].items():
        row = (f"{kind:6} {_fmt_poly(m['num']):>26} {_fmt_poly(m['den']):>34} "
               f"{m['delay']:9.4g} {m['mse']:10.3g} {m['fit_percent']:7.2f}")
        if has_true:
            row += f" {m.get('nugap', float('nan')):7.3f} {m.get('vinnicombe', float('nan')):6.3f}"
        lines.append(row)
    lines.append("")
    lines.append("tunings (predicted Ms on the model):")
    for kind, m in result["models"].items():
        for name, t in m.get("tunings", {}).items():
            if name == "fotd_equivalent":
                continue
            lines.append(f"  {kind:6} {name:10} {_fmt_tuning(t)}")
    tun = result["tuning"]
    lines.append(f"best model: {result['best']}  ->  PI {_fmt_tuning(tun['pi'])};  "
                 f"PID {_fmt_tuning(tun['pid'])}")
    return "\n".join(lines)


def replay_main(args: argparse.Namespace) -> int:
    """Identify a log, print the table, write JSON/plot; 0 or 2 (bad input)."""
    from .identify import identify_full, write_result
    from .readers import read_log

    true_model = None
    if (args.true_num is None) != (args.true_den is None):
        print("error: --true-num and --true-den go together", file=sys.stderr)
        return 2
    if args.true_den is not None:
        problem = None
        if not np.all(np.isfinite(args.true_num + args.true_den)):
            problem = "--true-num/--true-den: coefficients must be finite"
        elif args.true_den[0] == 0:
            problem = "--true-den: leading coefficient must be non-zero"
        elif len(np.trim_zeros(args.true_num, "f")) > len(args.true_den):
            problem = "--true-num: improper true model (numerator degree > denominator degree)"
        elif not (np.isfinite(args.true_delay) and args.true_delay >= 0):
            problem = f"--true-delay must be finite and >= 0, got {args.true_delay!r}"
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
        true_model = (args.true_num, args.true_den, args.true_delay)
    for opt in ("json", "plot"):  # fail before the work, and never with a traceback
        out = getattr(args, opt, None)
        if out and not os.path.isdir(os.path.dirname(os.path.abspath(out))):
            print(f"error: --{opt} {out}: directory does not exist", file=sys.stderr)
            return 2
    options: dict[str, Any] = {"dbc": args.dbc} if getattr(args, "dbc", None) else {}
    if getattr(args, "allow_incomplete", False):
        options["allow_incomplete"] = True
    try:
        exp = read_log(args.log, **options)
        ident = identify_full(exp, models=args.models, true_model=true_model,
                              with_bode=not getattr(args, "no_bode", False))
    except LogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (ArithmeticError, np.linalg.LinAlgError, ValueError) as exc:
        # numbers no model can be fitted to (values near the float range, a degenerate
        # time base, no usable response): still bad input, not a crash
        print(f"error: {args.log}: identification failed ({type(exc).__name__}: {exc})",
              file=sys.stderr)
        return 2
    print(format_table(ident.result))
    if args.json:
        write_result(args.json, ident.result)
        print(f"result written to {args.json}")
    if args.plot:
        from .plot import plot_identification

        plot_identification(ident, args.plot)
        print(f"figure written to {args.plot}")
    return 0


def add_worker_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spool", required=True, metavar="DIR",
                        help="spool directory (DIR/in, DIR/work, DIR/out)")
    parser.add_argument("--once", action="store_true",
                        help="process the jobs waiting in DIR/in and exit")
    parser.add_argument("--poll", type=float, default=0.2, metavar="S",
                        help="inbox polling interval in seconds (default 0.2)")


def worker_main(args: argparse.Namespace) -> int:
    """Serve the spool directory until SIGTERM/SIGINT (or until empty with --once)."""
    from .worker import SpoolWorker

    worker = SpoolWorker(args.spool, poll=args.poll)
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
                                description="identify FOTD/SOTD/SOZTD models from a log")
    add_replay_arguments(p)
    return replay_main(p.parse_args(argv))
