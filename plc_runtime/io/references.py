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
- an absent ``eds`` is the shipped CiA 401 EDS; a named one must exist where it is named
  (there is no fallback to a shipped file of the same name);
- an EDS must be readable by the canopen library and hold what the run uses: the
  producer heartbeat 0x1017, TPDO1 and RPDO1 (communication 0x1800 / 0x1400, mapping
  0x1A00 / 0x1600), and for each configured channel c the sub-index c of 0x6401 (an
  input) or 0x6411 (an output), INTEGER16 and PDO-mappable;
- an io-node configuration is built as ``softplc io-node`` builds it (plant, DBC, EDS,
  the bus typed), with the bus the run gives it, and nothing is opened; the node id it
  serves must be one the driver expects.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from identification.can_protocol import data_file
from plc_runtime.config.schema import ConfigError, fail, key_path, load_yaml, show

AI, AO = 0x6401, 0x6411
INTEGER16 = 0x0003
DEFAULT_EDS = "cia401_io.eds"
#: What commissioning and the module use besides the channels: name by index.
PDO_OBJECTS = {0x1017: "producer heartbeat time", 0x1400: "RPDO1 communication",
               0x1600: "RPDO1 mapping", 0x1800: "TPDO1 communication",
               0x1A00: "TPDO1 mapping"}
#: The bus a runtime's ``system`` gives the io-node it starts (``--interface/--channel``).
SYSTEM_BUS = {"interface": "remote", "channel": "ws://127.0.0.1:1/"}


def resolve(name: str, base: Path | None) -> Path:
    """``name`` relative to ``base`` (the directory of the file that names it)."""
    path = Path(name)
    return path if path.is_absolute() or base is None else base / path


def find_eds(name: Any, base: Path | None, where: str) -> Path:
    """The EDS a node names: the shipped one when ``name`` is None, else the file at
    ``name`` relative to ``base``, which must exist."""
    if name is None:
        return data_file(DEFAULT_EDS)
    if not isinstance(name, str):
        raise fail(where, f"must be a file name, got {show(name)}")
    path = resolve(name, base)
    if not path.is_file():
        raise fail(where, f"EDS file {show(name)} not found (looked for {path}; "
                          f"leave eds out for the shipped {DEFAULT_EDS})")
    return path


def check_eds(path: Path, where: str, *, inputs: list[int], outputs: list[int]) -> None:
    """``path`` is an EDS the run can use for these input/output channels (see the module
    docstring); a ConfigError at ``where`` names what is wrong."""
    od = _read_eds(path, where)
    for index, what in PDO_OBJECTS.items():
        if index not in od:
            raise fail(where, f"{path.name}: has no object 0x{index:04X} ({what})")
    for index, channels, kind in ((AI, inputs, "input"), (AO, outputs, "output")):
        for ch in channels:
            _check_channel(od, index, ch, kind, path, where)


def _read_eds(path: Path, where: str) -> Any:
    import canopen.objectdictionary

    try:
        return canopen.objectdictionary.import_od(str(path))
    except Exception as exc:  # noqa: BLE001 - any parse failure of a damaged file
        text = str(exc).splitlines()[0] if str(exc) else ""
        raise fail(where, f"{path.name}: not a readable EDS ({type(exc).__name__}: "
                          f"{text[:120]})") from None


def _check_channel(od: Any, index: int, ch: int, kind: str, path: Path, where: str) -> None:
    name = "0x6401 (analog inputs)" if index == AI else "0x6411 (analog outputs)"
    if index not in od:
        raise fail(where, f"{path.name}: has no object {name}, needed for {kind} channel {ch}")
    array = od[index]
    try:
        highest = int(array[0].default) if 0 in array.subindices else 0
        var = array.subindices[ch] if ch in array.subindices or ch > highest else array[ch]
    except (KeyError, TypeError, ValueError, AttributeError):
        raise fail(where, f"{path.name}: object {name} has no sub-index {ch} ({kind} channel "
                          f"{ch})") from None
    if getattr(var, "data_type", None) != INTEGER16:
        raise fail(where, f"{path.name}: 0x{index:04X}:{ch} is not INTEGER16 (data type "
                          f"0x{int(getattr(var, 'data_type', 0) or 0):04X})")
    if not getattr(var, "pdo_mappable", False):
        raise fail(where, f"{path.name}: 0x{index:04X}:{ch} is not PDO-mappable")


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

    eds_where = key_path(where, "eds")
    eds = find_eds(cfg.get("eds"), base, eds_where)
    slave = CanopenSlave(cfg, where, base=base)
    check_eds(eds, eds_where, inputs=[c for c, _, _ in slave.inputs],
              outputs=[c for c, _ in slave.outputs])
    return ("canopen", slave.node_id,
            f"CANopen CiA 401 module {slave.node_id}, EDS {eds.name}, inputs "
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
    """The files of a ``canopen_io`` entry: each node's EDS and the io-node its
    ``system`` starts."""
    base = getattr(build, "base_dir", None)
    nodes = params.get("nodes") or []
    for i, node in enumerate(nodes):
        w = key_path(key_path(key_path(where, "nodes"), i), "eds")
        eds = find_eds(node.get("eds"), base, w)
        check_eds(eds, w, inputs=_channels(node, "inputs"), outputs=_channels(node, "outputs"))
    served = _system_node(params, where, build, "canopen")
    if served is None:
        return []
    node_id, text = served
    ids = [n.get("node_id") for n in nodes]
    if node_id not in ids:
        raise fail(key_path(where, "nodes"), f"the io-node the system starts is node "
                                             f"{node_id}; no entry of nodes has that node_id "
                                             f"(got {ids})")
    return [text]


def _channels(node: dict[str, Any], key: str) -> list[int]:
    return [int(c["channel"]) for c in node.get(key) or []]


__all__ = ["AI", "AO", "DEFAULT_EDS", "PDO_OBJECTS", "resolve", "find_eds", "check_eds",
           "load_io_node", "check_io_node", "check_can_io", "check_canopen_io"]
