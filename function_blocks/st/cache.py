"""Compile ST sources once: syntax trees and generated Python cached in memory and on disk.

The blark parser (Earley) is slow, seconds per hundred lines on a loaded machine. Its
syntax tree of a file depends only on the file's text and the blark version, so it is
pickled under ``$SOFTPLC_ST_CACHE`` (default ``~/.cache/softplc/st``), keyed by their
SHA-256; the generated Python of a compilation unit likewise (keyed by all its texts and
the compiler version). A cache that cannot be read or written is skipped (compilation
still works); only this user's own cache directory is ever read.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
import types
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from function_blocks.st.errors import STError

_MEMORY: dict[str, CompiledUnit] = {}


@dataclass
class CompiledUnit:
    """The POUs of one compilation: name (as declared) → class or function."""

    pous: dict[str, Any]
    python: str
    key: str

    def __getitem__(self, name: str) -> Any:
        for k, v in self.pous.items():
            if k.lower() == name.lower():
                return v
        raise KeyError(f"no POU {name!r} (have: {', '.join(self.pous)})")

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name.lower() in (k.lower() for k in self.pous)


def _cache_dir() -> Path:
    env = os.environ.get("SOFTPLC_ST_CACHE")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "softplc" / "st"


def parse_cached(file: str, text: str, parse: Any) -> Any:
    """``parse(file, text)``, its result cached on disk by the text's hash."""
    import blark

    version = getattr(blark, "__version__", "?")
    key = hashlib.sha256(f"{version}\0{Path(file).name}\0{text}".encode()).hexdigest()[:24]
    path = _cache_dir() / f"tree-{key}.pickle"
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)  # noqa: S301 - our own cache of our own parse
    except Exception:  # missing, unreadable or stale: parse again
        pass
    tree = parse(file, text)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(tree, fh)
        tmp.replace(path)
    except Exception:  # a cache that cannot be written is skipped
        pass
    return tree


def compile_source(text: str, file: str = "<st>") -> CompiledUnit:
    return compile_texts([(file, text)])


def compile_files(paths: list[str | Path], with_library: bool = False) -> CompiledUnit:
    """Compile files together (one namespace); ``with_library`` adds the shipped sources."""
    sources: list[tuple[str, str]] = []
    if with_library:
        sources += _library_sources()
    for p in paths:
        path = Path(p)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise STError(str(path), None, "file", f"cannot read: {exc.strerror}") from exc
        sources.append((str(path), text))
    return compile_texts(sources)


def compile_texts(sources: list[tuple[str, str]]) -> CompiledUnit:
    from function_blocks.st.compiler import COMPILER_VERSION, Compiler

    h = hashlib.sha256(COMPILER_VERSION.encode())
    for name, text in sources:
        h.update(b"\0" + Path(name).name.encode() + b"\0" + text.encode())
    key = h.hexdigest()[:24]
    unit = _MEMORY.get(key)
    if unit is not None:
        return unit
    cached = _cache_dir() / f"{key}.py"
    python = None
    try:
        python = cached.read_text(encoding="utf-8")
    except OSError:
        pass
    if python is None:
        python = Compiler(sources).compile()
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            tmp = cached.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(python, encoding="utf-8")
            tmp.replace(cached)
        except OSError:
            pass
    modname = f"function_blocks.st._generated_{key}"
    module = types.ModuleType(modname)
    module.__file__ = str(cached)
    code = compile(python, f"<st {key}: {', '.join(Path(n).name for n, _ in sources)}>", "exec")
    sys.modules[modname] = module
    exec(code, module.__dict__)  # noqa: S102 - our own generated code
    for obj in module.POUS.values():
        if isinstance(obj, type):
            obj.__module__ = modname
    unit = CompiledUnit(dict(module.POUS), python, key)
    _MEMORY[key] = unit
    return unit


def library_files() -> list[Path]:
    """The shipped .st sources (package data), in compilation order."""
    root = resources.files("function_blocks.st") / "sources"
    return sorted(Path(str(p)) for p in root.iterdir() if p.name.endswith(".st"))


def _library_sources() -> list[tuple[str, str]]:
    return [(p.name, p.read_text(encoding="utf-8")) for p in library_files()]


def library() -> CompiledUnit:
    """The shipped library compiled as one unit (cached)."""
    return compile_texts(_library_sources())


def library_block(name: str) -> Any:
    """A compiled block of the shipped library by name, e.g. ``library_block('PID')``."""
    return library()[name]


def check_file(path: str | Path) -> list[STError]:
    """Syntax and support errors of one file compiled with the shipped library ([] = ok)."""
    try:
        compile_files([path], with_library=True)
    except STError as exc:
        return [exc]
    return []
