"""Guards on the code itself: no import cycle, no block above cyclomatic complexity 20, no
development history in the product's files. Each failure names the place to fix."""

import ast
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plc_runtime", "function_blocks", "identification", "plant_sim")
MAX_COMPLEXITY = 20


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def _runtime_nodes(tree: ast.AST):
    """Every node but those under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Our modules that ``name`` imports when it runs (function-level imports included)."""
    is_package = path.name == "__init__.py"
    targets = set()
    for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            candidates = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_package else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            candidates = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for candidate in candidates:
            while candidate and candidate not in modules:
                candidate = candidate.rpartition(".")[0]
            # a package's __init__ importing its own submodules is how it exposes its API,
            # not a dependency between layers
            if candidate and candidate != name and not (
                    is_package and candidate.startswith(name + ".")):
                targets.add(candidate)
    return targets


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    result: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in graph[node]:
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                result.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return result


def test_no_import_cycle():
    modules = _modules()
    graph = {name: _imports(name, path, modules) for name, path in modules.items()}
    cycles = _cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_block_above_the_complexity_limit():
    radon = pytest.importorskip("radon.complexity")
    over = []
    for path in _modules().values():
        for block in radon.cc_visit(path.read_text(encoding="utf-8")):
            if block.complexity > MAX_COMPLEXITY:
                where = path.relative_to(ROOT)
                over.append(f"{where}:{block.lineno} {block.fullname} ({block.complexity})")
    assert not over, f"blocks above cyclomatic complexity {MAX_COMPLEXITY}: " + ", ".join(over)


HISTORY = re.compile(
    r"\b(first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|\d+(st|nd|rd|th))"
    r" session\b|\b[Ii]ssues? #?\d+", re.IGNORECASE)
PRODUCT_FILES = ("plc_runtime", "function_blocks", "identification", "plant_sim", "configs",
                 "docs", "benchmarks", "tests", ".ci", "pyproject.toml", "README.md",
                 "BENCHMARKS.md")


def test_the_product_speaks_of_its_current_state_only():
    """History (rounds of work, issue numbers) belongs in CHANGELOG.md and commit messages."""
    files = subprocess.run(["git", "ls-files", *PRODUCT_FILES], cwd=ROOT, capture_output=True,
                           text=True, check=False).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    hits = []
    for name in files:
        path = ROOT / name
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            match = HISTORY.search(line)
            if match:
                hits.append(f"{name}:{number}: {match.group(0)!r}")
    assert not hits, f"{len(hits)} history phrases: " + "; ".join(hits[:40])
