"""The dependency rule of docs/ARCHITECTURE.md, checked on every import statement (lazy
imports inside functions included).

Inside ``plc_runtime`` the layers form a strict order; a module may import its own layer and
the layers below it, never above::

    core  <  config  <  io  <  programs  <  apps

Between the shipped packages: ``function_blocks`` imports nothing of ours; ``plant_sim``
only ``function_blocks``; ``identification`` never imports ``plc_runtime`` (the worker runs
on a machine without the runtime's I/O).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["core", "config", "io", "programs", "apps"]
OURS = {"plc_runtime", "function_blocks", "identification", "plant_sim"}
ALLOWED_PACKAGES = {
    "function_blocks": {"function_blocks"},
    "plant_sim": {"plant_sim", "function_blocks"},
    "identification": {"identification", "function_blocks", "plant_sim"},
    "plc_runtime": OURS,
}


def _imports(path: Path, rel: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``path`` (``rel`` in the tree)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = ".".join(rel.with_suffix("").parts[:-1])
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.append((node.lineno, mod))
            # ``from plc_runtime import apps`` names a layer through the attribute
            for alias in node.names:
                found.append((node.lineno, f"{mod}.{alias.name}"))
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "plc_runtime" or len(parts) < 2 or parts[1] not in LAYERS:
        return None
    return LAYERS.index(parts[1])


def _modules() -> list[Path]:
    return sorted(p for pkg in ALLOWED_PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _violations(path: Path, rel: Path) -> list[str]:
    top = rel.parts[0]
    own = _layer(".".join(rel.with_suffix("").parts))
    bad = []
    for line, mod in _imports(path, rel):
        first = mod.split(".")[0]
        if first in OURS and first not in ALLOWED_PACKAGES[top]:
            bad.append(f"{rel}:{line}: {top} must not import {mod}")
        target = _layer(mod)
        if own is not None and target is not None and target > own:
            bad.append(f"{rel}:{line}: plc_runtime.{LAYERS[own]} must not import {mod} "
                       f"(layer {LAYERS[target]} is above it)")
    return bad


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layer_rule(path: Path) -> None:
    bad = _violations(path, path.relative_to(ROOT))
    assert not bad, "\n".join(bad)


def test_every_runtime_module_is_in_a_layer() -> None:
    """No module floats outside the layers (only the package's own __init__/__main__)."""
    loose = [p.name for p in (ROOT / "plc_runtime").glob("*.py")
             if p.name not in {"__init__.py", "__main__.py"}]
    assert loose == []


def test_the_rule_catches_an_upward_import(tmp_path: Path) -> None:
    """The checker itself: an upward import in a core module is reported."""
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from plc_runtime.apps import cli\n    from . import io\n",
                     encoding="utf-8")
    bad = _violations(probe, Path("plc_runtime/core/probe.py"))
    assert any("must not import plc_runtime.apps" in b for b in bad)
    assert _violations(probe, Path("identification/probe.py"))  # identification -> runtime
