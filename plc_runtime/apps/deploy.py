"""Deployment helpers: ``softplc init DIR`` and ``softplc check CONFIG``.

``softplc init DIR`` copies the shipped example configurations, the DBC and the EDS files
(package data of ``softplc_configs``, found with ``importlib.resources``, so it works from
an installed wheel without the source tree) into ``DIR/configs/``; from ``DIR`` the README's
commands (``softplc run configs/double_tank.yaml --out out/demo``) then work as in a clone.
Existing files are kept unless ``--force``.

``softplc check CONFIG`` validates a configuration by the rules ``softplc run`` applies,
without running it: the schema, every program and driver (their factories build them),
every file an entry references (``plc_runtime.io.references``: the io-node configuration a
``system`` starts, DBC, EDS contents), nothing started, no bus opened; then it prints what
a run would open (buses, CANopen nodes, processes).  An io-node configuration (``softplc
io-node CONFIG``: a top-level ``plant:`` and no ``tasks:``) is checked as ``softplc io-node``
builds it (DBC node or, with ``protocol: canopen``, CiA 401 module).  Exit 0 valid, 2 not:
one line ``softplc check: error: FILE:key.path: reason``, for any input (a binary file, a
damaged EDS), never a traceback; a closed stdout (``| head``) is not an error.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from identification.can_protocol import data_dir
from plc_runtime.config.schema import Config, ConfigError, show

#: the kinds of shipped files ``init`` copies
SHIPPED = (".yaml", ".dbc", ".eds", ".st")  # .st: the ST programs a configuration runs


def shipped_files() -> list[Path]:
    """The data files shipped with the package (configurations, DBC, EDS)."""
    return sorted(p for p in data_dir().iterdir() if p.is_file() and p.suffix in SHIPPED)


def add_init_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", nargs="?", default=".",
                        help="target directory (default: the current one); files go to DIR/configs")
    parser.add_argument("--force", action="store_true", help="overwrite existing files")


def init_main(args: argparse.Namespace) -> int:
    """Copy the shipped configurations into ``DIR/configs``; 0 ok, 2 cannot write."""
    target = Path(args.dir) / "configs"
    try:
        target.mkdir(parents=True, exist_ok=True)
        copied, kept = [], []
        for src in shipped_files():
            dst = target / src.name
            if dst.exists() and not args.force:
                kept.append(dst.name)
                continue
            shutil.copyfile(src, dst)
            copied.append(dst.name)
    except OSError as exc:
        print(f"softplc init: cannot write {target}: {exc}", file=sys.stderr)
        return 2
    print(f"softplc init: {len(copied)} file(s) written to {target}: {', '.join(copied)}")
    if kept:
        print(f"softplc init: kept existing (use --force to overwrite): {', '.join(kept)}")
    print(f"next: cd {args.dir} && softplc run configs/double_tank.yaml --out out/demo")
    return 0


def add_check_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="the YAML configuration to validate (a runtime "
                                       "configuration or an io-node configuration)")
    parser.epilog = "exit codes: 0 valid, 2 invalid (one line: FILE:key.path: reason)"


def check_main(args: argparse.Namespace) -> int:
    """Validate ``args.config`` without running; 0 valid, 2 invalid (one error line)."""
    try:
        lines = check_file(args.config)
    except ConfigError as exc:
        return _error("check", str(exc))
    except Exception as exc:  # noqa: BLE001 - a bug of ours: still one line, never a traceback
        logging.getLogger("softplc").debug("check failed", exc_info=True)
        return _error("check", f"{args.config}: cannot be checked ({type(exc).__name__}: "
                               f"{exc}; -vv shows where)")
    return _emit(lines)


def check_file(path: str) -> list[str]:
    """What ``softplc check`` prints for a valid file; ConfigError for an invalid one.

    A runtime configuration is loaded and built as ``softplc run`` builds it (the schema,
    every program and driver factory, every referenced file: io-node configurations, DBC,
    EDS); nothing is started.  An io-node configuration (a top-level ``plant:`` and no
    ``tasks:``) is built as ``softplc io-node`` builds it, its bus not opened."""
    from plc_runtime.config.schema import load_yaml, parse_config
    from plc_runtime.io.references import check_io_node

    data = load_yaml(path)
    if _is_io_node(data):
        nested = data.get("io_node")
        _, _, what = check_io_node(dict(nested) if isinstance(nested, dict) else data, path)
        bus = data.get("bus")
        return [f"{path}: valid (I/O node: {what}; bus {show(bus) if bus else 'default'})"]
    return _check_runtime(parse_config(data, path))


def _is_io_node(data: Any) -> bool:
    if not isinstance(data, dict) or "tasks" in data:
        return False
    return "plant" in data or isinstance(data.get("io_node"), dict)


def _check_runtime(cfg: Config) -> list[str]:
    from plc_runtime.config.registry import BuildContext, build_executor, check_references

    executor = build_executor(cfg)
    rt = cfg.runtime
    lines = [f"{cfg.path}: valid",
             f"  runtime: clock={rt.clock} duration={rt.duration} out={rt.out}",
             f"  image: {len(cfg.image)} variable(s)"]
    for task in cfg.tasks:
        progs = ", ".join(p.type for p in task.programs) or "none"
        lines.append(f"  task {task.name}: interval {task.interval} s, programs: {progs}")
    for task in executor.tasks:
        for drv in task.drivers:
            lines.append(f"  io (task {task.name}): {_describe(drv)}")
    for dc in cfg.io:
        tc = next(t for t in cfg.tasks if t.name == dc.task)
        build = BuildContext(image=executor.image, runtime=cfg.runtime, task=tc,
                             base_dir=cfg.base_dir, config=cfg)
        for text in check_references(dc.type, dc.params, dc.where, build):
            lines.append(f"  {dc.where.partition(':')[2]} starts: {text}")
    return lines


def _emit(lines: list[str]) -> int:
    """Print the report; a reader that went away (``| head``) is not an error."""
    try:
        print("\n".join(lines), flush=True)
    except BrokenPipeError:
        _quiet_stdout()
    return 0


def _quiet_stdout() -> None:
    """stdout's reader is gone: point stdout at /dev/null, so that the interpreter's last
    flush does not raise BrokenPipeError again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _error(command: str, message: str) -> int:
    try:
        print(f"softplc {command}: error: {message}", file=sys.stderr, flush=True)
    except BrokenPipeError:
        pass
    return 2


def add_io_node_arguments(parser: argparse.ArgumentParser) -> None:
    from plc_runtime.io.can.node import add_arguments

    add_arguments(parser)


def io_node_main(args: argparse.Namespace) -> int:
    """``softplc io-node``: the configuration checked as ``softplc check`` checks it (an
    EDS or DBC named but missing is an error, never a shipped file instead), then run."""
    from plc_runtime.io.can.node import load_config, main
    from plc_runtime.io.references import check_io_node

    try:
        check_io_node(load_config(args), args.config)
    except ConfigError as exc:
        return _error("io-node", str(exc))
    return main(args)


def _describe(driver: Any) -> str:
    """What the driver would open at run time (from its own ``describe()`` if it has one)."""
    describe = getattr(driver, "describe", None)
    if callable(describe):
        return str(describe())
    return type(driver).__name__


__all__ = ["SHIPPED", "shipped_files", "add_init_arguments", "init_main",
           "add_check_arguments", "check_main", "check_file", "add_io_node_arguments",
           "io_node_main"]
