"""numpy's BLAS single-threaded in the identification's worker processes.

A worker runs one identification at a time on small dense problems (the fits' normal
equations, a few hundred frequency points), where a BLAS thread pool gains nothing and
costs much: its threads spin between calls on the cores the soft-PLC's scan and the other
workers need. Measured on the loaded 2-core machine: identifications of 10,000 samples,
one after another in one process, took 163-182 ms of CPU each with OpenBLAS's thread pool
and 96-113 ms without it; in the audit's pool a dot product over a day of samples took
0.36 ms with the pool and 0.012 ms without.

The variables are read by the BLAS when numpy is first imported in a process, so they are
set in the parent before a fork server or a spawned worker starts; a value the user set
is kept (``OPENBLAS_NUM_THREADS=4 softplc ...`` still gets four).
"""

from __future__ import annotations

import os

BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The variables that size numpy's BLAS thread pool (OpenBLAS, OpenMP, MKL)."""


def single_threaded_blas() -> None:
    """Ask for a single-threaded BLAS in processes started from now on (a value already
    set is kept; numpy reads them when it is imported)."""
    for var in BLAS_THREADS:
        os.environ.setdefault(var, "1")


__all__ = ["BLAS_THREADS", "single_threaded_blas"]
