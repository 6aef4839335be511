"""Deployment helpers: ``softplc init DIR`` and ``softplc check CONFIG``.

``softplc init DIR`` copies the shipped example configurations, the DBC and the EDS files
(package data of ``softplc_configs``, found with ``importlib.resources``, so it works from
an installed wheel without the source tree) into ``DIR/configs/``; from ``DIR`` the README's
commands (``softplc run configs/double_tank.yaml --out out/demo``) then work as in a clone.
Existing files are kept unless ``--force``.

``softplc check CONFIG`` validates a runtime configuration without running it: the schema,
every program and driver (their factories build them; nothing is started, no bus is opened),
and prints what a run would open (buses, CANopen nodes, processes).  Exit 0 valid, 2 not
(the one error line names the file, the key path and the reason).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Any

from identification.can_protocol import data_dir

#: the kinds of shipped files ``init`` copies
SHIPPED = (".yaml", ".dbc", ".eds")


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
    parser.add_argument("config", help="the YAML runtime configuration to validate")


def check_main(args: argparse.Namespace) -> int:
    """Validate ``args.config`` without running; 0 valid, 2 invalid."""
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import ConfigError, load_config

    try:
        cfg = load_config(args.config)
        executor = build_executor(cfg)
    except ConfigError as exc:
        print(f"softplc: configuration error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.config}: valid")
    rt = cfg.runtime
    print(f"  runtime: clock={rt.clock} duration={rt.duration} out={rt.out}")
    print(f"  image: {len(cfg.image)} variable(s)")
    for task in cfg.tasks:
        progs = ", ".join(p.type for p in task.programs) or "none"
        print(f"  task {task.name}: interval {task.interval} s, programs: {progs}")
    for task in executor.tasks:
        for drv in task.drivers:
            print(f"  io (task {task.name}): {_describe(drv)}")
    return 0


def _describe(driver: Any) -> str:
    """What the driver would open at run time (from its own ``describe()`` if it has one)."""
    describe = getattr(driver, "describe", None)
    if callable(describe):
        return str(describe())
    return type(driver).__name__
