"""The ``softplc`` command line.

``softplc run CONFIG [--sim | --realtime] [--duration S] [--speedup X] [--rt-priority N]
[--out DIR] [--diagnostics-json FILE]`` runs a configuration; ``softplc --version``;
other subcommands come from their modules (``replay``/``worker`` from
``identification.cli``, ``batch`` from ``plc_runtime.apps.batch``, ``io-node`` from
``plc_runtime.io.can.node`` through ``plc_runtime.apps.deploy``).  Such a module is only
imported when its subcommand is used, so a missing or broken one disables that subcommand
(its help says so) and nothing else.

Exit codes of ``run``: 0 the run ended normally; 1 a task faulted (watchdog or exception;
the run went on with safe outputs); 2 invalid configuration or arguments (nothing was
started); 3 the run could not start (a driver failed to open); 4 the I/O never came up
or was lost (a driver's bus never opened or no valid input frame arrived: ``io_up`` false
in its diagnostics; or during the run a bus went away or a module stopped: ``io_lost`` not
empty, also when the session otherwise completed; a warning is logged at once and a summary
printed at the end); 130 interrupted (Ctrl-C, after a clean shutdown).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from plc_runtime import __version__

EXIT_OK, EXIT_FAULT, EXIT_CONFIG, EXIT_START, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_NO_IO = 4
EXIT_BROKEN_PIPE = 141
"""The reader of stdout went away (``softplc audit ... | head``): 128 + SIGPIPE, as a shell
tool would end; the command stopped at that write."""

# subcommand -> (module, add-arguments function, main function, help)
PLUGIN_COMMANDS: dict[str, tuple[str, str, str, str]] = {
    "replay": ("identification.cli", "add_replay_arguments", "replay_main",
               "identify models from a recorded experiment log"),
    "worker": ("identification.cli", "add_worker_arguments", "worker_main",
               "run the identification worker (spool directory service)"),
    "audit": ("identification.audit.cli", "add_audit_arguments", "audit_main",
              "audit closed-loop historian records: which loops to retune, and how"),
    "batch": ("plc_runtime.apps.batch", "add_arguments", "main",
              "autotune the AMIGO test batch in simulated time"),
    "io-node": ("plc_runtime.apps.deploy", "add_io_node_arguments", "io_node_main",
                "serve a simulated plant as a CAN I/O node"),
    "init": ("plc_runtime.apps.deploy", "add_init_arguments", "init_main",
             "write the shipped example configurations, DBC and EDS files to DIR/configs"),
    "check": ("plc_runtime.apps.deploy", "add_check_arguments", "check_main",
              "validate a configuration without running it (commissioning)"),
    "st": ("plc_runtime.apps.st_check", "add_arguments", "main",
           "Structured Text: 'softplc st check FILE.st' reports syntax/support errors"),
    "retain": ("plc_runtime.apps.retain_cmd", "add_arguments", "main",
               "the RETAIN store: 'softplc retain show FILE' prints it"),
}


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _add_run(sub: Any) -> None:
    p = sub.add_parser(
        "run", help="run a PLC configuration (YAML)",
        description="Run the tasks of a configuration on the simulated or the real-time "
                    "clock, print the diagnostics table at the end.",
        epilog="exit codes: 0 ok, 1 a task faulted, 2 invalid configuration, "
               "3 could not start, 4 the I/O never came up or was lost, 130 interrupted")
    p.add_argument("config", help="the YAML configuration file")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--sim", dest="clock", action="store_const", const="sim",
                       help="simulated time: no sleeping, reproducible (overrides runtime.clock)")
    clock.add_argument("--realtime", dest="clock", action="store_const", const="realtime",
                       help="real time on the monotonic clock (overrides runtime.clock)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="run for S seconds of task time (overrides runtime.duration)")
    p.add_argument("--speedup", type=float, metavar="X",
                   help="real time only: task time runs X times faster (demos)")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="real time only: run the scans SCHED_FIFO at priority N (1..99; "
                        "needs the privilege, else a warning and normal priority)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory: diagnostics.json and program outputs "
                        "(overrides runtime.out)")
    p.add_argument("--diagnostics-json", metavar="FILE",
                   help="also write the diagnostics report as JSON to FILE")
    p.add_argument("--cold", action="store_true",
                   help="cold start: ignore the runtime.retain store (RETAIN variables from "
                        "the configuration; the store is written anew during the run)")
    p.set_defaults(func=run_main)


def _add_plugin(sub: Any, name: str, argv: Sequence[str]) -> None:
    module, add_fn, main_fn, text = PLUGIN_COMMANDS[name]
    chosen = next((a for a in argv if not a.startswith("-")), None)
    if name != chosen:  # not the chosen command: describe it without importing
        ok = _available(module)
        sub.add_parser(name, help=text if ok else f"{text} [unavailable: {module} not found]",
                       add_help=False)
        return
    try:
        mod = importlib.import_module(module)
        add, main = getattr(mod, add_fn), getattr(mod, main_fn)
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}"
        p = sub.add_parser(name, help=f"{text} [unavailable: {reason}]")
        p.set_defaults(func=lambda args, r=reason, n=name:
                       _unavailable(n, module, r))
        p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        return
    # the user's help: the command's own description/epilog when its add-arguments function
    # sets them (replay, worker), else the short text, never the module's developer docstring
    p = sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add(p)
    p.set_defaults(func=main)


def _unavailable(name: str, module: str, reason: str) -> int:
    print(f"softplc {name}: unavailable ({module} could not be loaded: {reason})",
          file=sys.stderr)
    return EXIT_CONFIG


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="softplc",
        description="A Python soft-PLC with a next-generation relay autotuner.",
        epilog="'softplc COMMAND --help' shows the options of a command.")
    parser.add_argument("--version", action="version", version=f"softplc {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_run(sub)
    for name in PLUGIN_COMMANDS:
        _add_plugin(sub, name, argv)
    return parser


def error(msg: str, command: str = "") -> None:
    """The one error format of every command: ``softplc[ COMMAND]: error: MESSAGE``."""
    where = f"softplc {command}".strip()
    print(f"{where}: error: {msg}", file=sys.stderr)


def _config_error(msg: str) -> int:
    error(msg, "run")
    return EXIT_CONFIG


def check_out_dir(path: str) -> str | None:
    """Why ``--out``/``runtime.out`` cannot hold the run's output (None: it can); creates
    the directory, so a bad one is found before the run, not after it."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        return f"--out {path}: exists and is not a directory"
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"--out {path}: cannot create the directory ({exc.strerror or exc})"
    if not os.access(p, os.W_OK | os.X_OK):
        return f"--out {path}: directory is not writable"
    return None


def _terminate_as_interrupt() -> Any:
    """Turn SIGTERM into KeyboardInterrupt (the executor's clean stop); main thread only."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def run_main(args: argparse.Namespace) -> int:
    """``softplc run``: load, validate and build everything, then run; see the exit codes.

    SIGTERM (a service manager stopping us) is handled like Ctrl-C from the first line on:
    during the run it is the executor's clean stop (outputs safe, drivers and child
    processes stopped, logs closed, the report written); before the scan loop has started
    (configuration, build, drivers opening) whatever was opened is closed again and the
    exit code is 130 as well, never a traceback."""
    previous = _terminate_as_interrupt()
    try:
        return _run_interruptible(args)
    except KeyboardInterrupt:
        error("interrupted before the run started (whatever was opened is closed again)", "run")
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


def _run_interruptible(args: argparse.Namespace) -> int:
    """The body of :func:`run_main`, with SIGTERM already turned into KeyboardInterrupt."""
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import ConfigError, load_config

    try:
        cfg = load_config(args.config)
        rt = cfg.runtime
        if args.clock:
            rt.clock = args.clock
        if args.duration is not None:
            if not args.duration > 0:
                return _config_error(f"--duration must be > 0, got {args.duration}")
            rt.duration = args.duration
        if args.speedup is not None:
            if not args.speedup > 0:
                return _config_error(f"--speedup must be > 0, got {args.speedup}")
            rt.speedup = args.speedup
        if args.rt_priority is not None:
            if not 1 <= args.rt_priority <= 99:
                return _config_error(f"--rt-priority must be in 1..99, got {args.rt_priority}")
            rt.rt_priority = args.rt_priority
        if args.out is not None:
            rt.out = args.out
        if rt.out is not None:
            problem = check_out_dir(str(rt.out))
            if problem:
                return _config_error(problem)
        if args.diagnostics_json and os.path.isdir(args.diagnostics_json):
            return _config_error(f"--diagnostics-json {args.diagnostics_json}: is a directory")
        executor = build_executor(cfg, cold=getattr(args, "cold", False))
    except ConfigError as exc:
        return _config_error(str(exc))
    executor.announce = lambda line: print(f"softplc: {line}", file=sys.stderr)
    if rt.duration is None:
        print("softplc: no duration given: running until a program stops the run or Ctrl-C",
              file=sys.stderr)
    if rt.clock == "sim" and rt.speedup != 1.0:
        print("softplc: note: --speedup has no effect in simulated time", file=sys.stderr)
    try:
        report = executor.run()
    except KeyboardInterrupt:  # a second interrupt while the run started or shut down
        phase = ("while the run was shutting down (outputs driven safe, whatever was opened "
                 "is closed again)" if executor.scanning else
                 "while the run was starting (whatever was opened is closed again)")
        error(f"interrupted {phase}", "run")
        return EXIT_INTERRUPTED
    except Exception as exc:  # a driver failed to open: nothing ran
        logging.getLogger("softplc").debug("start failed", exc_info=True)
        error(f"could not start: {type(exc).__name__}: {exc}", "run")
        return EXIT_START
    print(report.table())
    _write_reports(report, rt.out, args.diagnostics_json)
    return _exit_code(report)


def _write_reports(report: Any, out: str | None, extra: str | None) -> None:
    """diagnostics.json in ``out`` and/or ``extra``; a failure is reported, not raised."""
    targets = []
    if out is not None:
        targets.append(str(Path(out) / "diagnostics.json"))
    if extra:
        targets.append(extra)
    for t in targets:
        try:
            Path(t).parent.mkdir(parents=True, exist_ok=True)
            report.write_json(t)
        except OSError as exc:  # the run's outcome (exit code) must not be lost to this
            print(f"softplc: cannot write {t}: {exc}", file=sys.stderr)


def _exit_code(report: Any) -> int:
    """The exit code of a run that started (the I/O summary lines printed on the way)."""
    io_down = _io_summary(report.drivers)
    if report.faulted:
        for t in report.tasks:
            if t.get("fault_reason"):
                print(f"softplc run: task {t['task']} faulted: {t['fault_reason']}",
                      file=sys.stderr)
        print("softplc: a task faulted during the run (see the log)", file=sys.stderr)
        return EXIT_FAULT
    if report.stop_reason.startswith("interrupted"):
        return EXIT_INTERRUPTED
    return EXIT_NO_IO if io_down else EXIT_OK


def _io_summary(drivers: dict[str, dict[str, Any]]) -> bool:
    """Print one line per driver whose I/O had problems; True if one never came up or
    lost its I/O during the run."""
    down = False
    for name, diag in drivers.items():
        if not isinstance(diag, dict) or "io_up" not in diag:
            continue
        for event in diag.get("io_lost") or ():
            down = True
            print(f"softplc: the I/O was lost: driver {name}: {event}", file=sys.stderr)
        if not diag["io_up"]:
            down = True
            print(f"softplc: I/O never came up: driver {name}: {diag.get('io_summary')}",
                  file=sys.stderr)
        elif diag.get("io_summary"):
            print(f"softplc: warning: I/O of driver {name}: {diag['io_summary']}",
                  file=sys.stderr)
    return down


class _StdoutHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to the current ``sys.stdout`` (a redirection made after set-up included)."""

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stdout

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


def _not_console(record: logging.LogRecord) -> bool:
    from plc_runtime.core.console import is_console

    return not is_console(record)


def setup_logging(verbose: int) -> None:
    """stderr: records from WARNING (INFO with -v, DEBUG with -vv) as ``LEVEL logger:
    message``; stdout: the autotune session's console lines (``core.console.CONSOLE``: its step
    changes, its summary) as they are, at every verbosity. Calling it again replaces the
    stdout handler (one line per record)."""
    from plc_runtime.core.console import is_console

    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, _StdoutHandler):
            root.removeHandler(handler)
        elif type(handler) is logging.StreamHandler:  # basicConfig's: the console not twice
            handler.addFilter(_not_console)
    console = _StdoutHandler()
    console.setFormatter(logging.Formatter("%(message)s"))
    console.addFilter(is_console)
    root.addHandler(console)
    logging.getLogger("plc_runtime.programs.autotune").setLevel(min(level, logging.INFO))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``softplc`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_CONFIG
    setup_logging(args.verbose)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_CONFIG
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except BrokenPipeError:
        return _stdout_gone()


def _stdout_gone() -> int:
    """stdout's reader closed the pipe: no traceback, and no second error when Python
    flushes stdout at exit (stdout is pointed at the null device)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return EXIT_BROKEN_PIPE


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["EXIT_OK", "EXIT_FAULT", "EXIT_CONFIG", "EXIT_START", "EXIT_INTERRUPTED",
           "EXIT_NO_IO", "EXIT_BROKEN_PIPE", "PLUGIN_COMMANDS", "build_parser", "error",
           "check_out_dir", "run_main", "setup_logging", "main"]
