"""The files a configuration references, resolved and checked by the rules the run applies.

A runtime configuration names other files: a ``can_io`` or ``canopen_io`` driver's
``system.io_node`` (the I/O node's configuration, which the run starts as a process of its
own), a CANopen node's ``eds``, and the I/O node's own ``eds`` or ``dbc``.  Without these
checks a problem in one of them shows only once the run has started processes: an io-node
that exits at once, a node whose EDS cannot be read, a module without the mapped object.
Here it is a configuration error when the configuration is built
(:func:`plc_runtime.config.registry.build_executor` calls the check of each driver entry
after its factory), so ``softplc check`` and ``softplc run`` refuse it alike with one line
and exit 2, before anything starts.

The rules:

- a path is relative to the file that names it (a runtime configuration for its drivers'
  files, an io-node configuration for its own ``eds``/``dbc``);
- an EDS or DCF is found and checked by :mod:`plc_runtime.io.canopen.eds`, the one home
  of those rules, called by the ``canopen_io`` factory for each node and by the simulated
  module for its own file;
- an io-node configuration is built as ``softplc io-node`` builds it (plant, DBC, EDS,
  the bus typed), with the bus the run gives it, and nothing is opened; the node id it
  serves must be one the driver expects.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from plc_runtime.config.schema import ConfigError, fail, key_path, load_yaml, show

#: The bus a runtime's ``system`` gives the io-node it starts (``--interface/--channel``).
SYSTEM_BUS = {"interface": "remote", "channel": "ws://127.0.0.1:1/"}


def resolve(name: str, base: Path | None) -> Path:
    """``name`` relative to ``base`` (the directory of the file that names it)."""
    path = Path(name)
    return path if path.is_absolute() or base is None else base / path


# --- io-node configurations ------------------------------------------------------------
def load_io_node(path: Path | str) -> dict[str, Any]:
    """The mapping of an io-node configuration file (bounded YAML); ConfigError."""
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a YAML mapping (an io-node configuration)")
    nested = data.get("io_node")
    return dict(nested) if isinstance(nested, dict) else data


def check_io_node(cfg: dict[str, Any], path: Path | str) -> tuple[str, int, str]:
    """Build the io-node of ``cfg`` (read from ``path``) as ``softplc io-node`` would,
    without opening anything; returns (protocol, node id, a one-line description)."""
    base = Path(path).resolve().parent
    where = f"{path}:"
    protocol = cfg.get("protocol", "dbc")
    if protocol not in ("dbc", "canopen"):
        raise fail(key_path(where, "protocol"), f"must be dbc or canopen, got {show(protocol)}")
    try:
        if protocol == "canopen":
            return _check_canopen_node(cfg, where, base)
        from plc_runtime.io.can.node import IONode

        node = IONode(cfg, where, base=base)
    except ConfigError:
        raise
    except ValueError as exc:  # a check that does not name its file yet
        raise fail(where, str(exc)) from None
    return ("dbc", node.node_id, f"DBC I/O node {node.node_id}, DBC {node.codec.path.name}, "
                                 f"plant {type(node.plant).__name__}")


def _check_canopen_node(cfg: dict[str, Any], where: str, base: Path) -> tuple[str, int, str]:
    from plc_runtime.io.canopen.slave import CanopenSlave

    slave = CanopenSlave(cfg, where, base=base)   # its EDS found and checked
    return ("canopen", slave.node_id,
            f"CANopen CiA 401 module {slave.node_id}, EDS {slave.eds.name}, inputs "
            f"{', '.join(f'{n}->0x6401:{c}' for c, n, _ in slave.inputs)}, plant "
            f"{type(slave.plant).__name__}")


def _system_node(params: dict[str, Any], where: str, build: Any,
                 protocol: str) -> tuple[int, str] | None:
    """Check the io-node a driver's ``system`` starts; (node id, description) or None."""
    system = params.get("system")
    if not isinstance(system, dict) or not isinstance(system.get("io_node"), str):
        return None
    w = key_path(key_path(where, "system"), "io_node")
    config = getattr(build, "config", None)
    # the path as the user reads it: relative to the configuration file as it was named
    base = Path(config.path).parent if config is not None and config.path else \
        getattr(build, "base_dir", None)
    path = resolve(system["io_node"], base)
    try:
        kind, node_id, text = check_io_node(_as_started(path, system), path)
    except ConfigError as exc:
        raise fail(w, str(exc)) from None
    if kind != protocol:
        raise fail(w, f"{path.name} is a {kind} io-node; this driver speaks {protocol} "
                      f"(protocol: {protocol} in the io-node configuration)")
    return node_id, text


def _as_started(path: Path, system: dict[str, Any]) -> dict[str, Any]:
    """The io-node configuration as the system's io-node process reads it: the bus
    server's bus and the system's speedup replace the file's (``--interface``,
    ``--channel``, ``--speedup``)."""
    from plc_runtime.io.can.node import load_config

    args = argparse.Namespace(config=str(path), interface=SYSTEM_BUS["interface"],
                              channel=SYSTEM_BUS["channel"], duration=None, seed=None,
                              speedup=system.get("speedup") or None)
    return load_config(args)


# --- the driver types' checks (plc_runtime.config.registry.BUILTIN_REFERENCE_CHECKS) ----
def check_can_io(params: dict[str, Any], where: str, build: Any = None) -> list[str]:
    """The files of a ``can_io`` entry: the io-node its ``system`` starts (the DBC was
    loaded by the factory, relative to the configuration)."""
    served = _system_node(params, where, build, "dbc")
    if served is None:
        return []
    node_id, text = served
    expected = params.get("node_id", 1)
    if node_id != expected:
        raise fail(key_path(where, "node_id"), f"the io-node the system starts is node "
                                               f"{node_id}; this driver accepts node {expected}")
    return [text]


def check_canopen_io(params: dict[str, Any], where: str, build: Any = None) -> list[str]:
    """The files of a ``canopen_io`` entry: the io-node its ``system`` starts (each node's
    EDS was found and checked by the factory, :mod:`plc_runtime.io.canopen.eds`)."""
    served = _system_node(params, where, build, "canopen")
    if served is None:
        return []
    node_id, text = served
    ids = [n.get("node_id") for n in params.get("nodes") or []]
    if node_id not in ids:
        raise fail(key_path(where, "nodes"), f"the io-node the system starts is node "
                                             f"{node_id}; no entry of nodes has that node_id "
                                             f"(got {ids})")
    return [text]


__all__ = ["SYSTEM_BUS", "resolve", "load_io_node", "check_io_node", "check_can_io",
           "check_canopen_io"]
