"""The CAN log formats, registered without importing python-can or cantools.

python-can and cantools take about half a second to import; a plain ``t,u,y`` CSV never
needs them. The formats python-can reads are registered here with a reader that imports
:mod:`identification.readers.can_log` on first use, and ``.csv`` with a sniffer that reads
the header line only: python-can's own CSV starts with
:data:`identification.readers.can_csv.CAN_CSV_HEADER`.
"""

from __future__ import annotations

from typing import Any

from ..errors import LogError
from ..experiment import Experiment
from . import register_reader
from .can_csv import CAN_CSV_HEADER, EXTENSIONS, sniff_can_csv


def read_can_log(path: str, **options: Any) -> Experiment:
    """:func:`identification.readers.can_log.read_can_log`, imported on first use."""
    try:
        from .can_log import read_can_log as read
    except ModuleNotFoundError as exc:
        raise LogError(path, f"reading a CAN log needs python-can and cantools ({exc})") \
            from None
    return read(path, **options)


for _ext in EXTENSIONS:
    register_reader(_ext, read_can_log)
register_reader(".csv", read_can_log, sniff=sniff_can_csv)

__all__ = ["CAN_CSV_HEADER", "EXTENSIONS", "read_can_log", "sniff_can_csv"]
