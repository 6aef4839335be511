"""Files written whole or not at all, and JSON that every reader can parse.

The one home of two contracts the runtime, the worker and the reports share (the runtime
imports it from here: ``identification`` is the package both sides have):

- ``atomic_write(path)``: a context manager that yields a file object on a temporary
  file in the same directory (a dot-file ``.<name>.<random>.tmp``, so a directory scanner
  that skips dot-files never sees it), then flushes, ``fsync``s and ``os.replace``s it onto
  ``path``.  A reader sees the old file or the complete new one, never half a file, also
  after a crash; on an exception the temporary file is removed and ``path`` untouched.
  ``atomic_write_text`` and ``write_json`` are built on it.
- ``json_safe(obj)``: plain JSON types only: numpy scalars and arrays converted, tuples
  to lists, keys to strings, NaN and ±inf to ``null`` (standard JSON has no NaN; Python's
  ``json`` would write a bare ``NaN`` that other parsers reject).  ``write_json`` always
  applies it and refuses anything left that is not JSON (``allow_nan=False``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from enum import Enum
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = ["atomic_write", "atomic_write_text", "json_safe", "write_json"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], *, newline: str | None = None,
                 encoding: str = "utf-8") -> Iterator[IO[str]]:
    """``with atomic_write(path) as fh: ...``: ``path`` appears complete when the block
    ends without an exception (temporary file, flush, fsync, ``os.replace``)."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                               dir=target.parent if str(target.parent) else ".")
    try:
        with os.fdopen(fd, "w", newline=newline, encoding=encoding) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (see ``atomic_write``)."""
    with atomic_write(path) as fh:
        fh.write(text)


def json_safe(obj: Any) -> Any:
    """``obj`` with plain JSON types only (see the module doc); NaN/inf become None."""
    if isinstance(obj, dict):
        return {_key(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Enum) and isinstance(obj, str):
        return obj.value
    return obj


def _key(k: Any) -> str:
    return k.value if isinstance(k, Enum) else str(k)


def write_json(path: str | os.PathLike[str], data: Any, *, indent: int | None = 1,
               default: Callable[[Any], Any] | None = None) -> None:
    """Write ``json_safe(data)`` as standard JSON, atomically, with a final newline.

    ``default`` converts what is still not JSON (e.g. ``str``); without it such a value
    raises ``TypeError`` before anything is written."""
    text = json.dumps(json_safe(data), indent=indent, allow_nan=False, default=default)
    atomic_write_text(path, text + "\n")
