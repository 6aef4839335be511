"""The mark of a console line: a log record a program wants the operator to see as it is.

A program logs its console lines (a step change, a summary) with ``extra=CONSOLE``;
``softplc run`` shows those records on stdout without level or logger (:func:`is_console`)
and the other records on stderr.  The mark lives in the core so that the command line can
set up its handlers without importing any program.
"""

from __future__ import annotations

import logging

CONSOLE = {"console": True}
"""``extra`` of a log record that is one of a program's console lines."""


def is_console(record: logging.LogRecord) -> bool:
    """The record is a console line (logged with ``extra=CONSOLE``)."""
    return bool(getattr(record, "console", False))


__all__ = ["CONSOLE", "is_console"]
