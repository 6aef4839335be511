"""Errors of the Structured Text front end: one format, naming file, line, column and construct."""

from __future__ import annotations


class STError(Exception):
    """A syntax or support error in an ST source: ``FILE:LINE:COL: construct: reason``.

    ``line`` and ``column`` (1-based) are those of the offending token where the parser
    gives them; a file-level error (cannot read) has neither."""

    def __init__(self, file: str, line: int | None, construct: str, reason: str,
                 column: int | None = None) -> None:
        self.file = file
        self.line = line
        self.column = column
        self.construct = construct
        self.reason = reason
        where = file
        if line:
            where += f":{line}" + (f":{column}" if column else "")
        super().__init__(f"{where}: {construct}: {reason}")


class STRuntimeError(RuntimeError):
    """An IEC run-time error inside a compiled block (array index out of range)."""


class STWatchdogExpired(STRuntimeError):
    """A compiled block ran past the deadline its caller set (``runtime.WATCHDOG``): raised
    at a loop back-edge or a recursive call, so a runaway loop is stopped mid-scan."""
