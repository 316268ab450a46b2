"""A one-slot, latest-wins channel for snapshots between two processes (shared memory).

The writer (a worker process) overwrites the slot with each new payload; the reader
(the server process) copies out the newest one when it wants one. Nothing queues: a
reader that looks rarely (a slow live view) simply skips the payloads it never saw,
and a reader that does not look costs the writer one memory copy per payload.

Layout of one slot: a header of three little-endian uint64 (``seq``: number of
payloads written, ``tag``: the writer's label of the payload, e.g. the job it belongs
to; ``size``: payload length [bytes]) followed by ``capacity`` payload bytes. One
cross-process lock guards header and payload, so a reader never sees a torn payload.
If the writer dies while holding the lock, readers time out and keep what they had.
"""

from __future__ import annotations

import struct
from multiprocessing.context import BaseContext
from typing import Any

__all__ = ["SlotPair", "SnapshotSlot"]

_HEADER = struct.Struct("<QQQ")


class SnapshotSlot:
    """One latest-wins slot in a shared buffer (both processes hold the same buffer/lock).

    Args:
        buffer: a shared byte buffer (``multiprocessing`` ``RawArray('B', n)``) of at
            least ``offset + 24 + capacity`` bytes.
        lock: a ``multiprocessing`` lock shared by both processes.
        offset: where the slot starts in ``buffer`` [bytes].
        capacity: largest payload [bytes].
    """

    def __init__(self, buffer: Any, lock: Any, offset: int, capacity: int) -> None:
        self._view = memoryview(buffer).cast("B")
        if offset < 0 or offset + _HEADER.size + capacity > len(self._view):
            raise ValueError(
                f"capacity: slot at {offset} + {capacity} bytes exceeds {len(self._view)} bytes"
            )
        self._lock = lock
        self._offset = offset
        self.capacity = capacity
        self._data = offset + _HEADER.size

    def write(self, tag: int, payload: bytes, timeout_s: float = 1.0) -> bool:
        """Replace the slot's payload; False if it is too large or the lock timed out."""
        n = len(payload)
        if n > self.capacity:
            return False
        if not self._lock.acquire(timeout=timeout_s):
            return False
        try:
            seq = _HEADER.unpack_from(self._view, self._offset)[0]
            self._view[self._data : self._data + n] = payload
            _HEADER.pack_into(self._view, self._offset, seq + 1, tag, n)
        finally:
            self._lock.release()
        return True

    def seq(self) -> int:
        """Payloads written so far (read without the lock: a hint for "anything new?")."""
        return int(_HEADER.unpack_from(self._view, self._offset)[0])

    def read(
        self, tag: int, newer_than: int = 0, timeout_s: float = 0.05
    ) -> tuple[int, bytes] | None:
        """``(seq, payload)`` if the slot holds a payload of ``tag`` newer than ``newer_than``.

        Returns None when there is nothing newer of that tag, or the lock timed out
        (the writer is stuck or dead).
        """
        if self.seq() <= newer_than:
            return None
        if not self._lock.acquire(timeout=timeout_s):
            return None
        try:
            seq, got_tag, n = _HEADER.unpack_from(self._view, self._offset)
            if got_tag != tag or seq <= newer_than:
                return None
            payload = bytes(self._view[self._data : self._data + n])
        finally:
            self._lock.release()
        return int(seq), payload


class SlotPair:
    """The two snapshot slots of one worker: the latest snapshot, the latest with an image.

    Created in the parent with :meth:`create`; pass :attr:`buffer` and :attr:`lock` to
    the child, which rebuilds the same pair with ``SlotPair(buffer, lock, capacity)``.
    """

    def __init__(self, buffer: Any, lock: Any, capacity: int) -> None:
        self.buffer = buffer
        self.lock = lock
        self.capacity = capacity
        stride = _HEADER.size + capacity
        self.latest = SnapshotSlot(buffer, lock, 0, capacity)
        self.image = SnapshotSlot(buffer, lock, stride, capacity)

    @classmethod
    def create(cls, ctx: BaseContext, capacity: int) -> SlotPair:
        """A fresh pair in new shared memory of ``ctx`` (zeroed: no payload yet)."""
        size = 2 * (_HEADER.size + capacity)
        return cls(ctx.RawArray("B", size), ctx.Lock(), capacity)
