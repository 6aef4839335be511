"""Compile ST sources once: the generated Python cached in memory and on disk.

The generated Python of a compilation unit is stored under ``$SOFTPLC_ST_CACHE`` (default
``~/.cache/softplc/st``, see ``function_blocks.st.parsing``, which caches the syntax trees
there too), keyed by the SHA-256 of all its texts and the compiler version. A cache that
cannot be read or written is skipped (compilation still works).
"""

from __future__ import annotations

import hashlib
import os
import sys
import types
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from function_blocks.st.compiler import COMPILER_VERSION, Compiler
from function_blocks.st.errors import STError
from function_blocks.st.parsing import cache_dir

_MEMORY: dict[str, CompiledUnit] = {}


@dataclass
class CompiledUnit:
    """The POUs of one compilation: name (as declared) → class or function; ``notes``:
    what the compiler ignored (pragmas), one ``FILE:LINE:COL: note: ...`` line each."""

    pous: dict[str, Any]
    python: str
    key: str
    notes: list[str] = field(default_factory=list)

    def __getitem__(self, name: str) -> Any:
        for k, v in self.pous.items():
            if k.lower() == name.lower():
                return v
        raise KeyError(f"no POU {name!r} (have: {', '.join(self.pous)})")

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name.lower() in (k.lower() for k in self.pous)


def compile_source(text: str, file: str = "<st>", loop_checks: bool = True) -> CompiledUnit:
    return compile_texts([(file, text)], loop_checks=loop_checks)


def compile_files(paths: list[str | Path], with_library: bool = False) -> CompiledUnit:
    """Compile files together (one namespace); ``with_library`` adds the shipped sources."""
    sources: list[tuple[str, str]] = []
    for p in paths:
        path = Path(p)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise STError(str(path), None, "file", f"cannot read: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise STError(str(path), None, "file", f"not UTF-8 text ({exc.reason} at byte "
                          f"{exc.start})") from exc
        sources.append((str(path), text))
    library: list[tuple[str, str]] = []
    if with_library:
        # a library file given itself (checking the shipped sources) is not added twice
        own = {_real(p) for p in paths}
        library = [(p.name, p.read_text(encoding="utf-8")) for p in library_files()
                   if _real(p) not in own]
    return compile_texts(library + sources, library=len(library))


def _real(path: str | Path) -> str:
    try:
        return str(Path(path).resolve())
    except OSError:
        return str(path)


def compile_texts(sources: list[tuple[str, str]], library: int = 0,
                  loop_checks: bool = True) -> CompiledUnit:
    """Compile ``sources`` (file name, text) as one unit; the first ``library`` of them are
    the shipped library (a user POU reusing one of its names is then an error);
    ``loop_checks=False`` without the watchdog's deadline checks (benchmarks)."""
    h = hashlib.sha256(f"{_compiler_key()}\0{library}\0{loop_checks}".encode())
    for name, text in sources:
        h.update(b"\0" + name.encode() + b"\0" + text.encode())  # the path: it is in the code
    key = h.hexdigest()[:24]
    unit = _MEMORY.get(key)
    if unit is not None:
        return unit
    cached = cache_dir() / f"{key}.py"
    python = None
    notes: list[str] = []
    try:
        python = cached.read_text(encoding="utf-8")
        notes = [ln[len("# note: "):] for ln in python.splitlines()
                 if ln.startswith("# note: ")]
    except OSError:
        pass
    if python is None:
        compiler = Compiler(sources, library, loop_checks)
        python = compiler.compile()
        lib_files = {name for name, _ in sources[:library]}
        notes = [n for n in compiler.notes if n.split(":", 1)[0] not in lib_files]
        python = "".join(f"# note: {n}\n" for n in notes) + python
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
    unit = CompiledUnit(dict(module.POUS), python, key, notes)
    _MEMORY[key] = unit
    return unit


_COMPILER_KEY: list[str] = []


def _compiler_key() -> str:
    """The compiler's version and the hash of its own sources: a changed compiler never
    reuses code generated by another."""
    if not _COMPILER_KEY:
        h = hashlib.sha256(COMPILER_VERSION.encode())
        here = Path(__file__).parent
        for name in ("compiler.py", "codegen.py", "model.py", "types.py", "parsing.py"):
            try:
                h.update((here / name).read_bytes())
            except OSError:
                pass
        _COMPILER_KEY.append(h.hexdigest()[:16])
    return _COMPILER_KEY[0]


def library_files() -> list[Path]:
    """The shipped .st sources (package data), in compilation order."""
    root = resources.files("function_blocks.st") / "sources"
    return sorted(Path(str(p)) for p in root.iterdir() if p.name.endswith(".st"))


def _library_sources() -> list[tuple[str, str]]:
    return [(p.name, p.read_text(encoding="utf-8")) for p in library_files()]


def library(loop_checks: bool = True) -> CompiledUnit:
    """The shipped library compiled as one unit (cached)."""
    return compile_texts(_library_sources(), loop_checks=loop_checks)


def library_block(name: str) -> Any:
    """A compiled block of the shipped library by name, e.g. ``library_block('PID')``."""
    return library()[name]


def check_file(path: str | Path) -> list[STError]:
    """Syntax and support errors of one file compiled with the shipped library ([] = ok);
    a file of the library itself is checked with the rest of the library."""
    try:
        compile_files([path], with_library=True)
    except STError as exc:
        return [exc]
    return []
