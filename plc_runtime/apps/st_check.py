"""``softplc st check FILE.st [...]``: syntax and support errors of Structured Text sources.

Each file is parsed with blark and compiled together with the shipped library
(``function_blocks/st/sources``, so a program may use PID, Autotuner, ... and the IEC
standard blocks). Errors are reported like configuration errors, one line each
(``softplc st: error: FILE:LINE:COL: construct: reason``); exit 0 if every file compiles,
2 otherwise. A file of the shipped library is checked with the rest of the library; a
user POU named like a library block is an error naming both places. Pragmas are ignored
with a note each (on stderr). ``--python`` prints the generated Python of a file that
compiles.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

EXIT_OK, EXIT_ERROR = 0, 2


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="st_command", metavar="ST_COMMAND")
    check = sub.add_parser("check", help="report syntax and support errors of .st files",
                           description=__doc__)
    check.add_argument("files", nargs="+", metavar="FILE.st")
    check.add_argument("--no-library", action="store_true",
                       help="compile the file alone, without the shipped library")
    check.add_argument("--python", action="store_true",
                       help="print the generated Python of each file that compiles")


def main(args: Any) -> int:
    if getattr(args, "st_command", None) != "check":
        print("softplc st: a command is needed: softplc st check FILE.st", file=sys.stderr)
        return EXIT_ERROR
    from function_blocks.st import STError, compile_files

    status = EXIT_OK
    for path in args.files:
        try:
            unit = compile_files([path], with_library=not args.no_library)
        except STError as exc:
            print(f"softplc st: error: {exc}", file=sys.stderr)
            status = EXIT_ERROR
            continue
        for note in unit.notes:
            print(f"softplc st: {note}", file=sys.stderr)
        pous = [f"{_kind(obj)} {name}" for name, obj in unit.pous.items()
                if getattr(obj, "ST_FILE", None) == str(path)]
        print(f"{path}: ok ({', '.join(pous) or 'no POUs'})")
        if args.python:
            print(unit.python)
    return status


def _kind(obj: Any) -> str:
    return getattr(obj, "ST_KIND", "FUNCTION")
