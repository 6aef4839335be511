"""``softplc retain show FILE``: print a RETAIN store (``runtime.retain``).

The store is read and checked as a warm restart reads it (JSON, format, version,
checksum); exit 0 and one line per retained value, or exit 2 with
``softplc retain: error: FILE: reason`` for a missing, foreign or damaged file.
``--json`` prints the checked content as JSON instead.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

EXIT_OK, EXIT_ERROR = 0, 2


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Show the RETAIN store a run with runtime.retain writes: the blocks' "
                     "RETAIN variables per program, as a warm restart would restore them.")
    p.epilog = ("examples:\n  softplc retain show out/retain.json\n"
                "  softplc retain show out/retain.json --json\n\n"
                "exit codes: 0 the store is sound and printed; 2 missing, not a store, or "
                "damaged (checksum)")
    sub = p.add_subparsers(dest="retain_command", metavar="RETAIN_COMMAND")
    show = sub.add_parser("show", help="print a retain store (checked)",
                          description=__doc__,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    show.add_argument("file", metavar="FILE", help="the store (runtime.retain)")
    show.add_argument("--json", action="store_true", help="print the content as JSON")


def main(args: Any) -> int:
    from plc_runtime.core.retain import RetainError, format_store, read_store

    if getattr(args, "retain_command", None) != "show":
        print("softplc retain: error: a command is needed: softplc retain show FILE",
              file=sys.stderr)
        return EXIT_ERROR
    try:
        data = read_store(args.file)
    except RetainError as exc:
        print(f"softplc retain: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    try:
        if args.json:
            print(json.dumps(data, indent=1, sort_keys=True, allow_nan=True))
        else:
            print(format_store(data))
    except BrokenPipeError:   # `... | head`: the reader has gone, not an error of the store
        return EXIT_OK
    return EXIT_OK


__all__ = ["add_arguments", "main"]
