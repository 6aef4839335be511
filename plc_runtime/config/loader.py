"""Bounded YAML loading: what an adversarial or damaged configuration file can cost.

``yaml.safe_load`` alone is not enough for a file anyone may edit: a 690-byte alias bomb
("billion laughs") expands to gigabytes when the document is walked, a 1,000-deep
nesting overflows the interpreter's stack in the composer, a duplicate key silently
keeps the last value, and bytes that are not UTF-8 raise ``UnicodeDecodeError``.
:func:`load_yaml_text` refuses all of these with one :class:`YAMLLimitError` line:

- the file is at most :data:`MAX_BYTES` bytes and must be UTF-8;
- nesting is at most :data:`MAX_DEPTH` levels (checked while composing, before the
  recursion gets deep);
- the document, with every alias expanded, has at most :data:`MAX_NODES` nodes (anchors
  and aliases stay usable for sharing a block; a recursive alias is refused);
- a mapping key appears once (``<<`` merge keys may still be overridden, that is what
  they are for).
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from plc_runtime.core.errors import PlcRuntimeError

MAX_BYTES = 1_048_576
"""Largest configuration file accepted (1 MiB; the shipped ones are under 4 kB)."""
MAX_DEPTH = 64
"""Deepest nesting of mappings/lists accepted (the shipped schema needs 5)."""
MAX_NODES = 100_000
"""Most nodes of the document with every alias expanded."""


class YAMLLimitError(PlcRuntimeError, ValueError):
    """The text is not a bounded, well-formed YAML document; the message says why."""


_MERGE = "tag:yaml.org,2002:merge"


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader that limits nesting while composing and refuses duplicate keys."""

    _depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node:  # type: ignore[override]
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise YAMLLimitError(f"nested deeper than {MAX_DEPTH} levels at line "
                                     f"{mark.line + 1}")
            return super().compose_node(parent, index)  # type: ignore[no-any-return]
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if not isinstance(key_node, ScalarNode) or key_node.tag == _MERGE:
                    continue
                key = self.construct_object(key_node)
                if key in seen:
                    raise YAMLLimitError(f"duplicate key {_short(key)} at line "
                                         f"{key_node.start_mark.line + 1} (a key may appear "
                                         f"once per mapping)")
                seen.add(key)
        return super().construct_mapping(node, deep=deep)  # type: ignore[no-any-return]


def _short(v: Any, limit: int = 60) -> str:
    r = repr(v)
    return r if len(r) <= limit else r[:limit] + "..."


def _expanded_size(root: Node) -> int:
    """Nodes of the document with aliases expanded (memoised: a DAG costs its node count).

    Raises YAMLLimitError for a recursive alias or more than MAX_NODES nodes.
    """
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise YAMLLimitError("recursive alias (a node that contains itself)")
        active.add(key)
        total = 1
        if isinstance(node, SequenceNode):
            total += sum(size(child) for child in node.value)
        elif isinstance(node, MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        active.discard(key)
        if total > MAX_NODES:
            raise YAMLLimitError(f"more than {MAX_NODES} nodes with aliases expanded "
                                 f"(an alias bomb?)")
        sizes[key] = total
        return total

    return size(root)


def decode(data: bytes) -> str:
    """UTF-8 text of ``data`` (at most MAX_BYTES); YAMLLimitError naming the bad byte."""
    if len(data) > MAX_BYTES:
        raise YAMLLimitError(f"file is {len(data)} bytes, more than the limit of {MAX_BYTES}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise YAMLLimitError(f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                             f"{exc.start})") from None


def load_yaml_text(text: str) -> Any:
    """Parse one bounded YAML document (see the module docstring).

    Raises YAMLLimitError for a limit and ``yaml.YAMLError`` for a syntax error.
    """
    if len(text) > MAX_BYTES:
        raise YAMLLimitError(f"text is {len(text)} characters, more than the limit of "
                             f"{MAX_BYTES}")
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def load_yaml_file(path: str) -> Any:
    """Read and parse a bounded YAML file; OSError, YAMLLimitError or yaml.YAMLError."""
    with open(path, "rb") as fh:
        data = fh.read(MAX_BYTES + 1)
    return load_yaml_text(decode(data))


__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "YAMLLimitError", "decode",
           "load_yaml_text", "load_yaml_file"]
