"""Parse ST with blark; syntax trees cached on disk (blark's Earley parser is slow).

The syntax tree of a file depends only on the file's text and the blark version, so it is
pickled under ``$SOFTPLC_ST_CACHE`` (default ``~/.cache/softplc/st``), keyed by their
SHA-256. A cache that cannot be read or written is skipped; only this user's own cache
directory is ever read.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path
from typing import Any

import blark

from function_blocks.st.errors import STError


def cache_dir() -> Path:
    env = os.environ.get("SOFTPLC_ST_CACHE")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "softplc" / "st"


def parse(file: str, text: str) -> Any:
    """blark's syntax tree of one source (``STError`` at the offending token on a syntax
    error), cached on disk by the text's hash."""
    version = getattr(blark, "__version__", "?")
    key = hashlib.sha256(f"{version}\0{Path(file).name}\0{text}".encode()).hexdigest()[:24]
    path = cache_dir() / f"tree-{key}.pickle"
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)  # noqa: S301 - our own cache of our own parse
    except Exception:  # missing, unreadable or stale: parse again
        pass
    tree = parse_uncached(file, text)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(tree, fh)
        tmp.replace(path)
    except Exception:  # a cache that cannot be written is skipped
        pass
    return tree


def parse_uncached(file: str, text: str) -> Any:
    result = blark.parse_source_code(text, fn=file)
    exc = result.exception
    if exc is not None:
        line, column = getattr(exc, "line", None), getattr(exc, "column", None)
        token = getattr(exc, "token", None)
        char = getattr(exc, "char", None)
        if token is not None and str(token):
            reason = f"unexpected {str(token)[:40]!r}"
        elif token is not None:
            reason = "unexpected end of the source"
        elif char is not None:
            reason = f"unexpected {char!r}"
        else:
            reason = str(exc).strip().splitlines()[0][:120]
        raise STError(file, line if isinstance(line, int) and line > 0 else None, "syntax",
                      reason, column if isinstance(column, int) and column > 0 else None)
    return result.transform()
