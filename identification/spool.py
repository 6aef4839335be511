"""Spool-directory claims that hold with any number of workers, even after a SIGKILL.

The spool layout is ``DIR/in/`` (new jobs), ``DIR/work/`` (claimed jobs), ``DIR/out/``
(results); the runtime side is ``plc_runtime.core.handoff.SpoolHandoff``.  This module is
the worker side's one home (the runtime's ``spool_claim``/``spool_finish`` use it too).

Protocol (version 2):

- A worker owns a tag ``<host>-<pid>-<random>`` and, for its whole life, an exclusive
  ``flock`` on ``DIR/work/.owner-<tag>.lock`` (taken on a temporary name, then renamed, so
  the lock file never exists unlocked).  The kernel drops the lock when the process dies,
  however it dies: that is how another worker tells a dead owner from a busy one.
- Claiming: rename ``DIR/in/<id>.json`` to ``DIR/work/<id>~<tag>.json``; the rename
  succeeds for exactly one worker.  A claimed job whose ``DIR/out/<id>.json`` already
  exists is dropped, not run (its result was written before a crash).
- Finishing: write ``DIR/out/<id>.json`` atomically, then delete the claim.
- Recovery (at start and every ``recover_every`` s): a claim whose owner's lock can be
  taken (the owner is dead) is deleted when its result exists, else renamed back to
  ``DIR/in/<id>.json`` (one recovering worker wins the rename).  A live worker's claims
  are never touched - the version-1 bug of a second worker moving a running job back.
  Claims without a tag (version 1) count as a dead owner's.
- Clean-up: results older than ``result_ttl`` s are deleted by the workers; the runtime
  deletes a result once it has read it (``SpoolTicket``).

``flock`` works on local file systems and on Linux NFSv4 (lock emulation); a spool on a
file system without locks is not safe with more than one worker.
"""

from __future__ import annotations

import fcntl
import os
import socket
import time
import uuid
import weakref
from pathlib import Path
from typing import Any

from .fileio import write_json

SEP = "~"


def spool_layout(root: str | os.PathLike[str]) -> tuple[Path, Path, Path]:
    """Create (if needed) and return DIR/in, DIR/work, DIR/out."""
    base = Path(root)
    dirs = (base / "in", base / "work", base / "out")
    for d in dirs:
        d.mkdir(parents=True, exist_ok=True)
    return dirs


def job_id_of(claim: Path) -> str:
    """The job id of a claim file ``<id>~<tag>.json`` (or a version-1 ``<id>.json``)."""
    return claim.stem.split(SEP, 1)[0]


def _owner_of(claim: Path) -> str | None:
    parts = claim.stem.split(SEP, 1)
    return parts[1] if len(parts) == 2 else None


def _owner_alive(lock: Path) -> bool:
    """Whether a process holds ``lock``; a dead owner's lock file is removed."""
    try:
        fd = os.open(lock, os.O_RDWR)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return True
    try:
        lock.unlink(missing_ok=True)  # dead: nobody holds it; tidy up while we hold it
    finally:
        os.close(fd)
    return False


def _close_fd(fd: int, lock: Path) -> None:
    lock.unlink(missing_ok=True)
    os.close(fd)


class SpoolClaims:
    """One worker's view of the spool: its owner lock, claims, finishing and recovery."""

    def __init__(self, root: str | os.PathLike[str], *, result_ttl: float = 7 * 86400.0,
                 recover_every: float = 5.0) -> None:
        self.inbox, self.work, self.outbox = spool_layout(root)
        self.result_ttl = result_ttl
        self.recover_every = recover_every
        host = "".join(c if c.isalnum() or c in "-_." else "_" for c in socket.gethostname())
        self.owner = f"{host[:40]}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self._lock_fd: int | None = None
        self._lock_path = self.work / f".owner-{self.owner}.lock"
        self._next_recover = 0.0
        self._next_purge = 0.0
        self.open()

    def open(self) -> None:
        """Take the owner lock (idempotent; done by the constructor)."""
        if self._lock_fd is not None:
            return
        tmp = self.work / f".owner-{self.owner}.lock.tmp"
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.replace(tmp, self._lock_path)
        self._lock_fd = fd
        self._finalizer = weakref.finalize(self, _close_fd, fd, self._lock_path)

    def close(self) -> None:
        """Give up the owner lock (the worker stops); claims left behind get recovered."""
        if self._lock_fd is not None:
            self._finalizer()  # removes the lock file, closes the descriptor (once)
            self._lock_fd = None

    def __enter__(self) -> SpoolClaims:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- claiming --------------------------------------------------------------------
    def claim(self) -> Path | None:
        """Claim the next job in name order; the claim file, or None when there is none."""
        for job in sorted(self.inbox.glob("*.json")):
            if job.name.startswith(".") or not job.is_file():  # a directory is no job
                continue
            target = self.work / f"{job.stem}{SEP}{self.owner}.json"
            try:
                os.replace(job, target)
            except FileNotFoundError:  # another worker took it
                continue
            if (self.outbox / f"{job.stem}.json").exists():  # done before a crash
                target.unlink(missing_ok=True)
                continue
            return target
        return None

    def release(self, claim: Path) -> None:
        """Drop a finished claim (after its result was written)."""
        claim.unlink(missing_ok=True)

    def finish(self, claim: Path, reply: dict[str, Any]) -> Path:
        """Write the result of ``claim`` atomically, then drop the claim; the result path."""
        out = self.outbox / f"{job_id_of(claim)}.json"
        write_json(out, reply, indent=None)
        self.release(claim)
        return out

    # --- recovery and clean-up -------------------------------------------------------
    def recover(self) -> int:
        """Put dead owners' unfinished claims back into DIR/in; the number re-queued."""
        requeued = 0
        for claim in sorted(self.work.glob("[!.]*.json")):
            owner = _owner_of(claim)
            if owner == self.owner:
                continue
            if owner is not None and _owner_alive(self.work / f".owner-{owner}.lock"):
                continue
            job_id = job_id_of(claim)
            if (self.outbox / f"{job_id}.json").exists():
                claim.unlink(missing_ok=True)  # finished; killed before dropping the claim
                continue
            try:
                os.replace(claim, self.inbox / f"{job_id}.json")
                requeued += 1
            except FileNotFoundError:  # another worker recovered it first
                continue
        return requeued

    def purge_results(self, now: float | None = None) -> int:
        """Delete results older than ``result_ttl`` s; the number deleted."""
        now = time.time() if now is None else now
        removed = 0
        for res in self.outbox.glob("[!.]*.json"):
            try:
                if now - res.stat().st_mtime > self.result_ttl:
                    res.unlink()
                    removed += 1
            except FileNotFoundError:
                continue
        return removed

    def housekeeping(self) -> None:
        """Recovery every ``recover_every`` s and result clean-up every minute."""
        now = time.monotonic()
        if now >= self._next_recover:
            self.recover()
            self._next_recover = now + self.recover_every
        if now >= self._next_purge:
            self.purge_results()
            self._next_purge = now + 60.0


__all__ = ["SEP", "spool_layout", "job_id_of", "SpoolClaims"]
