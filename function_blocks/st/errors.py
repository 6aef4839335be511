"""Errors of the Structured Text front end: one format, naming file, line and construct."""

from __future__ import annotations


class STError(Exception):
    """A syntax or support error in an ST source: ``FILE:LINE: construct: reason``."""

    def __init__(self, file: str, line: int | None, construct: str, reason: str) -> None:
        self.file = file
        self.line = line
        self.construct = construct
        self.reason = reason
        where = f"{file}:{line}" if line else file
        super().__init__(f"{where}: {construct}: {reason}")


class STRuntimeError(RuntimeError):
    """An IEC run-time error inside a compiled block (array index out of range)."""
