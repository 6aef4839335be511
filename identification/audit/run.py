"""Many records through one job function: the audit's local process pool or a cluster.

- :func:`local_pool`: ``jobs`` worker processes (forkserver), started once for all the
  records, numpy's BLAS single-threaded in each (:mod:`identification.blas`). One worker
  per core fills the machine already, and a BLAS thread pool in every worker of a busy
  machine turns the audit's dot products over a day of samples into waits (the indices
  of a record took five times as long).
- :func:`map_bounded`: every item through an executor (the local pool, or a Dask
  cluster's :meth:`distributed.Client.get_executor`) with at most ``in_flight`` submitted
  at a time, the replies in input order. ``prepare`` turns an item into the job's argument
  when it is submitted (for a cluster: read the record's bytes), so memory holds
  ``in_flight`` records, not the plant's. A job whose future fails (a worker killed, a
  Dask worker lost) gives ``{"ok": False, "error", "kind": "internal"}`` in its place.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from typing import Any

from ..blas import BLAS_THREADS, single_threaded_blas


@contextlib.contextmanager
def local_pool(jobs: int) -> Iterator[Executor]:
    """A process pool of ``jobs`` workers for the block (see the module doc). The BLAS
    variables are set in this process's environment, which the fork server and the
    workers inherit."""
    single_threaded_blas()
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods
                                          else "spawn")
    pool = ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=context,
                               initializer=single_threaded_blas)
    try:
        yield pool
    finally:
        pool.shutdown(cancel_futures=True)


def _reply(fut: Future[Any]) -> dict[str, Any]:
    try:
        return dict(fut.result())
    except Exception as exc:  # noqa: BLE001 - the job's own errors come as dicts
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "kind": "internal"}


def map_bounded(fn: Callable[..., dict[str, Any]], items: list[Any], executor: Executor,
                in_flight: int, prepare: Callable[[Any], Any] | None = None,
                **kw: Any) -> list[dict[str, Any]]:
    """``fn(prepare(item), **kw)`` for every item on ``executor``, at most ``in_flight``
    at a time; the replies in input order (see the module doc)."""
    out: list[dict[str, Any] | None] = [None] * len(items)
    pending: dict[Future[Any], int] = {}
    nxt = 0
    while nxt < len(items) or pending:
        while nxt < len(items) and len(pending) < max(1, in_flight):
            arg = prepare(items[nxt]) if prepare else items[nxt]
            pending[executor.submit(fn, arg, **kw)] = nxt
            nxt += 1
        done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
        for fut in done:
            out[pending.pop(fut)] = _reply(fut)
    return [r if r is not None else {"ok": False, "error": "no reply", "kind": "internal"}
            for r in out]


__all__ = ["BLAS_THREADS", "single_threaded_blas", "local_pool", "map_bounded"]
