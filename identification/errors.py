"""Error classes of the identification worker.

Every problem with an input log is a :class:`LogError` naming the file, the reason and,
where it applies, the line; the CLI prints it and exits with code 2 without writing a
result.  Problems with an experiment that came in memory (no file) use ``path="<memory>"``.
"""

from __future__ import annotations


class IdentificationError(Exception):
    """Base class of the worker's own errors (anything else is a bug)."""


class LogError(IdentificationError):
    """A log (file or experiment dict) that cannot be identified from.

    ``path`` names the source, ``reason`` says what is wrong, ``line`` is the 1-based line
    of a text file where the problem was found (None when it is not about one line).
    """

    def __init__(self, path: str, reason: str, line: int | None = None) -> None:
        self.path = str(path)
        self.reason = reason
        self.line = line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {reason}")


class JobError(IdentificationError):
    """A worker job payload that is malformed (not a log problem)."""


def check_log_path(path: str) -> None:
    """Raise :class:`LogError` if ``path`` is not an existing regular file.

    The first check of every log reader (``read_log``); it lives here, in a module with no
    imports, so the command line reports a missing or wrong path before it loads numpy,
    scipy or the CAN libraries.
    """
    import os

    if os.path.isdir(path):
        raise LogError(path, "is a directory, not a log file (give the .csv/.blf/.asc file "
                             "inside it, e.g. experiment.csv)")
    if not os.path.exists(path):
        raise LogError(path, "no such file")
    if not os.path.isfile(path):
        raise LogError(path, "not a regular file")


__all__ = ["IdentificationError", "LogError", "JobError", "check_log_path"]
