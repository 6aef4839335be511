"""Deployment helpers: ``softplc init DIR`` and ``softplc check CONFIG``.

``softplc init DIR`` copies the shipped example configurations, the DBC and the EDS files
(package data of ``softplc_configs``, found with ``importlib.resources``, so it works from
an installed wheel without the source tree) into ``DIR/configs/``; from ``DIR`` the README's
commands (``softplc run configs/double_tank.yaml --out out/demo``) then work as in a clone.
Existing files are kept unless ``--force``.

``softplc check CONFIG`` validates a runtime configuration without running it: the schema,
every program and driver (their factories build them; nothing is started, no bus is opened),
and prints what a run would open (buses, CANopen nodes, processes).  An I/O-node
configuration (``softplc io-node CONFIG``: a top-level ``plant:`` and no ``tasks:``) is
checked as one (DBC node or, with ``protocol: canopen``, CiA 401 module).  Exit 0 valid, 2
not (the one error line names the file, the key path and the reason).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path
from typing import Any

from identification.can_protocol import data_dir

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
    parser.add_argument("config", help="the YAML runtime configuration to validate")


def check_main(args: argparse.Namespace) -> int:
    """Validate ``args.config`` without running; 0 valid, 2 invalid."""
    from plc_runtime.config.registry import build_executor
    from plc_runtime.config.schema import ConfigError, load_config

    node = _io_node_config(args.config)
    if node is not None:
        return _check_io_node(node, args.config)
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


def _io_node_config(path: str) -> dict[str, Any] | None:
    """The mapping of an I/O-node configuration file, or None (a runtime configuration or
    unreadable: the runtime loader reports it)."""
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError):
        return None
    if isinstance(data, dict) and "plant" in data and "tasks" not in data:
        return data
    return None


def _check_io_node(cfg: dict[str, Any], path: str) -> int:
    """Build the node (plant, checks) without opening its bus; 0 valid, 2 not."""
    from plc_runtime.config.schema import ConfigError

    try:
        if cfg.get("protocol") == "canopen":
            from plc_runtime.io.canopen.slave import CanopenSlave

            slave = CanopenSlave(cfg, path, base=Path(path).resolve().parent)
            what = (f"CANopen CiA 401 module, node {slave.node_id}, EDS {slave.eds.name}, "
                    f"inputs {[(c, n) for c, n, _ in slave.inputs]}")
        else:
            from plc_runtime.io.can.node import IONode

            node = IONode(cfg, path)
            what = f"DBC I/O node, node id {node.node_id}, plant {type(node.plant).__name__}"
    except (ConfigError, ValueError) as exc:
        print(f"softplc: configuration error: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: valid (I/O node: {what}; bus {cfg.get('bus')})")
    return 0


def _describe(driver: Any) -> str:
    """What the driver would open at run time (from its own ``describe()`` if it has one)."""
    describe = getattr(driver, "describe", None)
    if callable(describe):
        return str(describe())
    return type(driver).__name__


__all__ = ["SHIPPED", "shipped_files", "add_init_arguments", "init_main",
           "add_check_arguments", "check_main"]
