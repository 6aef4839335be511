"""What identifies a CAN log without python-can: the extensions and python-can's CSV header.

Shared by the format registration (:mod:`identification.readers.can_formats`) and the
reader itself (:mod:`identification.readers.can_log`).
"""

from __future__ import annotations

CAN_CSV_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"
EXTENSIONS = (".blf", ".asc", ".log", ".trc", ".db", ".mf4")


def sniff_can_csv(path: str) -> bool:
    """True if the file starts with python-can's CSV header."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        return fh.readline().strip().replace(" ", "") == CAN_CSV_HEADER


__all__ = ["CAN_CSV_HEADER", "EXTENSIONS", "sniff_can_csv"]
