"""The configuration reference (docs/CONFIGURATION.md), generated from the declarations.

    python -m plc_runtime.config.reference --write docs/CONFIGURATION.md   # regenerate
    python -m plc_runtime.config.reference --check docs/CONFIGURATION.md   # exit 1 if stale

Every :class:`~plc_runtime.config.schema.Section` declared with ``declare`` - the top
level, runtime, image, tasks, watchdog, and the parameters of every built-in program and
driver type that declares them - becomes a table: key, type, default, range, units,
meaning.  The built-in types' modules are imported first so that their declarations are
made; a type that validates by hand is listed with the module whose docstring documents
it.  tests/test_config_reference.py keeps the file in step with the code.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path
from typing import Any

from plc_runtime.config.registry import BUILTIN_DRIVERS, BUILTIN_PROGRAMS
from plc_runtime.config.schema import REQUIRED, Key, Section, declared_sections

HEADER = """\
# Configuration reference

Generated from the declarations in the code by
`python -m plc_runtime.config.reference --write docs/CONFIGURATION.md`; do not edit by hand
(tests/test_config_reference.py fails when this file and the code disagree).

Every key is checked when the file is loaded, before anything starts: an unknown or
duplicate key, a wrong type, a value out of range or not finite is one error line
`FILE:key.path: reason` and `softplc run` exits with 2.  Loading is bounded: at most
1 MiB, UTF-8, nesting at most 64 levels, at most 100,000 nodes with aliases expanded.
Numbers are SI units (seconds) unless the units column says otherwise.
"""


def _fmt_number(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    if math.isinf(x):
        return "∞" if x > 0 else "-∞"
    return f"{x:g}"


def _type_of(key: Key) -> str:
    if key.kind == "string" and key.choices:
        return " \\| ".join(f"`{c}`" for c in key.choices)
    if key.kind == "list" and key.section is not None:
        return f"list of {key.section.title} mappings"
    if key.kind == "list" and key.item:
        return f"list of {key.item}"
    if key.kind == "dict" and key.section is not None:
        return f"mapping of name → {key.section.title} mapping"
    if key.kind == "dict":
        return f"mapping of name → {_type_of(Key('', key.item or 'any'))}"
    if key.kind == "pair":
        return "[low, high]"
    if key.kind in ("var", "number|var") and key.types:
        return f"{key.kind} ({'/'.join(key.types)})"
    return key.kind


def _default_of(key: Key) -> str:
    if key.default is REQUIRED:
        return "**required**"
    if key.default is None:
        return "—"
    if isinstance(key.default, bool):
        return f"`{str(key.default).lower()}`"
    if isinstance(key.default, float):
        return _fmt_number(key.default)
    if key.default in ({}, []):
        return f"`{key.default!r}`"
    return f"`{key.default}`"


def _range_of(key: Key) -> str:
    parts = []
    if key.gt is not None:
        parts.append(f"> {_fmt_number(key.gt)}")
    if key.min is not None:
        parts.append(f"≥ {_fmt_number(key.min)}")
    if key.max is not None:
        parts.append(f"≤ {_fmt_number(key.max)}")
    if key.directions:
        parts.append(" or ".join(key.directions))
    return ", ".join(parts) or "—"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def section_table(name: str, section: Section) -> str:
    """One section as a Markdown heading, its doc and a table of its keys."""
    lines = [f"## {name}", ""]
    if section.doc:
        lines += [section.doc, ""]
    if section.open:
        lines += ["Other keys are the type's parameters (see the type's section).", ""]
    lines += ["| key | type | default | range | units | meaning |",
              "|---|---|---|---|---|---|"]
    for k in section.keys:
        lines.append(f"| `{k.name}` | {_type_of(k)} | {_default_of(k)} | {_range_of(k)} | "
                     f"{k.units or '—'} | {_cell(k.doc)} |")
    return "\n".join(lines) + "\n"


def plant_tables() -> str:
    """The ``plant:`` section (sim_plant driver, io-node) from plant_sim's declarations."""
    from plant_sim.factory import COMMON_KEYS, REQUIRED_KEY, TYPE_KEYS_DECLARED

    def row(k: Any) -> str:
        default = ("**required**" if k.default is REQUIRED_KEY else "—" if k.default is None
                   else f"`{k.default!r}`")
        bound = "—" if k.minimum is None else f"{'>' if k.strict else '≥'} {k.minimum:g}"
        return f"| `{k.name}` | {k.kind} | {default} | {bound} | {k.units or '—'} | " \
               f"{_cell(k.doc)} |"

    head = ["| key | type | default | range | units | meaning |", "|---|---|---|---|---|---|"]
    lines = ["## plant (sim_plant driver, io-node)", "",
             "The simulated plant (`plant_sim.factory.make_plant`); keys of every type:", "",
             *head, *(row(k) for k in COMMON_KEYS), ""]
    for kind, keys in TYPE_KEYS_DECLARED.items():
        lines += [f"### plant type `{kind}`", "", *head, *(row(k) for k in keys), ""]
    return "\n".join(lines)


def _undeclared(kind: str, table: dict[str, str], sections: dict[str, Section]) -> list[str]:
    lines = []
    for name, target in sorted(table.items()):
        if f"{kind} {name}" not in sections:
            module = target.partition(":")[0]
            lines.append(f"- `{name}`: validated by `{target}`; its keys are documented "
                         f"in the docstring of `{module}`.")
    return lines


#: Modules that declare sections besides the built-in types' own (the bus, the io-nodes,
#: a program's ``log:``).
DECLARING_MODULES = ("plc_runtime.io.can.bus", "plc_runtime.io.can.node",
                     "plc_runtime.io.canopen.slave", "plc_runtime.io.can.recorder")
#: The sections of plc_runtime.config.schema, in the order the reference lists them.
SCHEMA_SECTIONS = ("runtime", "image[]", "tasks[].watchdog", "tasks[]", "top level", "io[]",
                   "tasks[].programs[]")


def load_declarations() -> dict[str, Section]:
    """Import the modules that declare sections, return every section."""
    targets = (*BUILTIN_PROGRAMS.values(), *BUILTIN_DRIVERS.values(), *DECLARING_MODULES)
    for target in targets:
        try:
            importlib.import_module(target.partition(":")[0])
        except ImportError:  # an optional dependency missing: listed as undeclared
            continue
    return declared_sections()


def render() -> str:
    """The whole reference as Markdown."""
    sections = load_declarations()
    # a fixed order, whatever order the modules happened to be imported in
    core = [n for n in SCHEMA_SECTIONS if n in sections]
    core += sorted(n for n in sections
                   if n not in SCHEMA_SECTIONS and not n.startswith(("program ", "driver ")))
    types = sorted(n for n in sections if n.startswith(("program ", "driver ")))
    parts = [HEADER]
    parts += [section_table(n, sections[n]) for n in core]
    parts += [section_table(n, sections[n]) for n in types]
    parts.append(plant_tables())
    rest = (_undeclared("program", BUILTIN_PROGRAMS, sections)
            + _undeclared("driver", BUILTIN_DRIVERS, sections))
    if rest:
        parts.append("## Types that validate their own keys\n\n" + "\n".join(rest) + "\n")
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plc_runtime.config.reference",
                                 description="Generate docs/CONFIGURATION.md.")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--write", metavar="FILE", help="write the reference to FILE")
    group.add_argument("--check", metavar="FILE", help="exit 1 when FILE is not up to date")
    args = ap.parse_args(argv)
    text = render()
    if args.write:
        Path(args.write).write_text(text, encoding="utf-8")
        return 0
    if args.check:
        current: Any = Path(args.check).read_text(encoding="utf-8") \
            if Path(args.check).exists() else None
        if current != text:
            print(f"{args.check} is out of date: run python -m plc_runtime.config.reference "
                  f"--write {args.check}", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["HEADER", "section_table", "plant_tables", "load_declarations", "render", "main"]
