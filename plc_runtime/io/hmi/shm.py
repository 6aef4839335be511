"""A seqlock over shared memory: one writer (the scan thread), any number of readers.

Layout of a slot: ``seq`` (u64), ``length`` (u32), then ``length`` bytes of payload.  The
writer makes ``seq`` odd, copies the payload, makes it even again: it never waits for a
reader.  A reader copies ``seq``, the payload and ``seq`` again and retries while they
differ or are odd (a write was under way), so it always gets one whole snapshot, never a
mixture of two scans.  x86-64 and ARM64 CPython: the stores of one process are seen in
program order by the other for this pattern (the GIL's own barriers on the writer side).
"""

from __future__ import annotations

import struct
import time
from multiprocessing import shared_memory

_HEAD = struct.Struct("<QI")
HEAD_SIZE = _HEAD.size


def _buffer(shm: shared_memory.SharedMemory) -> memoryview:
    buf = shm.buf
    if buf is None:  # closed
        raise ValueError("the shared memory is closed")
    return buf


class PayloadTooLarge(ValueError):
    """The payload does not fit the slot (it is dropped, counted by the caller)."""


class SeqlockWriter:
    """Owns the shared memory of ``slots`` (name -> capacity in bytes) and writes them."""

    def __init__(self, slots: dict[str, int]) -> None:
        self.layout: dict[str, tuple[int, int]] = {}
        offset = 0
        for name, size in slots.items():
            self.layout[name] = (offset, size)
            offset += HEAD_SIZE + size
        self.shm = shared_memory.SharedMemory(create=True, size=offset)
        _buffer(self.shm)[:offset] = bytes(offset)
        self._seq = dict.fromkeys(slots, 0)

    @property
    def name(self) -> str:
        return self.shm.name

    def write(self, slot: str, payload: bytes) -> None:
        offset, size = self.layout[slot]
        if len(payload) > size:
            raise PayloadTooLarge(f"{slot}: {len(payload)} bytes > capacity {size}")
        buf = _buffer(self.shm)
        seq = self._seq[slot] + 1
        _HEAD.pack_into(buf, offset, seq, len(payload))          # odd: write under way
        start = offset + HEAD_SIZE
        buf[start:start + len(payload)] = payload
        _HEAD.pack_into(buf, offset, seq + 1, len(payload))      # even: consistent
        self._seq[slot] = seq + 1

    def close(self) -> None:
        try:
            self.shm.close()
        finally:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


class SeqlockReader:
    """Attaches to a writer's shared memory by name and layout."""

    def __init__(self, name: str, layout: dict[str, tuple[int, int]]) -> None:
        self.shm = shared_memory.SharedMemory(name=name)
        # The writer owns (and unlinks) the segment: this process's resource tracker must
        # not unlink it when the reader exits (Python < 3.13 has no track=False).
        try:
            from multiprocessing import resource_tracker

            resource_tracker.unregister(self.shm._name, "shared_memory")  # type: ignore[attr-defined]
        except Exception:  # pragma: no cover - tracker internals differ
            pass
        self.layout = layout
        self.last_seq = dict.fromkeys(layout, 0)

    def read(self, slot: str, *, if_newer: bool = True, tries: int = 1000) -> bytes | None:
        """The slot's newest payload; None if unchanged since the last read (``if_newer``)
        or never written."""
        offset, _size = self.layout[slot]
        buf = _buffer(self.shm)
        for _ in range(tries):
            seq1, length = _HEAD.unpack_from(buf, offset)
            if seq1 == 0 or (if_newer and seq1 == self.last_seq[slot]):
                return None
            if seq1 & 1:
                time.sleep(0)
                continue
            start = offset + HEAD_SIZE
            data = bytes(buf[start:start + length])
            seq2, _ = _HEAD.unpack_from(buf, offset)
            if seq1 == seq2:
                self.last_seq[slot] = seq1
                return data
        return None

    def close(self) -> None:
        self.shm.close()


__all__ = ["HEAD_SIZE", "PayloadTooLarge", "SeqlockWriter", "SeqlockReader"]
