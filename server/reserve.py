"""Disk space held in reserve next to the run database, released when the disk is full.

SQLite needs a little free space even to delete (WAL mode appends the changed pages to
the write-ahead log) and to mark runs ``interrupted`` at start-up. On a full disk both
would fail, and nothing could ever free space through the API. So the store keeps a file
of ``size_bytes`` of allocated zeros beside the database; when a delete, a run's end or
the start-up write hits a full disk, the store deletes this file and tries again. It makes
the file again once the disk has room (see `server.store.RunStore`).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import shutil
from pathlib import Path

__all__ = ["SpaceReserve", "format_bytes"]

log = logging.getLogger(__name__)


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"1.5 MB"`` (decimal units)."""
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


class SpaceReserve:
    """``size_bytes`` of allocated bytes in ``parts`` files beside ``path``, made on demand
    and released one part at a time (a start-up may need space twice: to open the
    database after a crash and to mark its runs interrupted).

    Args:
        path: the reserve's base name (on the database's file system); the parts are
            ``<path>.0`` … ``<path>.<parts - 1>``.
        size_bytes: how much to hold in all [bytes] (0: no reserve).
        parts: how many files the reserve is split into.
    """

    def __init__(self, path: Path, size_bytes: int, parts: int = 4) -> None:
        self.path = Path(path)
        self.size_bytes = max(0, int(size_bytes))
        self.parts = max(1, int(parts))
        self.part_bytes = -(-self.size_bytes // self.parts)

    def _part(self, i: int) -> Path:
        return self.path.with_name(f"{self.path.name}.{i}")

    def _held(self, i: int) -> bool:
        try:
            return self._part(i).stat().st_size >= self.part_bytes
        except OSError:
            return False

    @property
    def held(self) -> bool:
        """Whether the whole reserve is on disk."""
        return self.size_bytes == 0 or all(self._held(i) for i in range(self.parts))

    def free_bytes(self) -> int:
        """Free space of the file system the reserve is on [bytes]."""
        try:
            return int(shutil.disk_usage(self.path.parent).free)
        except OSError:
            return 0

    def make(self) -> bool:
        """Allocate the reserve (no-op when held); False if the disk has no room for it."""
        return self.size_bytes == 0 or all(
            self._held(i) or self._make_part(i) for i in range(self.parts)
        )

    def _make_part(self, i: int) -> bool:
        part = self._part(i)
        tmp = part.with_name(part.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                try:
                    os.posix_fallocate(fd, 0, self.part_bytes)
                except OSError as exc:  # no fallocate here (or no room): write zeros
                    if exc.errno == errno.ENOSPC:
                        raise
                    block = b"\0" * (1 << 20)
                    left = self.part_bytes
                    while left > 0:
                        left -= os.write(fd, block[: min(left, len(block))])
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, part)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            if exc.errno != errno.ENOSPC:
                log.warning("could not make the disk reserve %s: %s", self.path, exc)
            return False
        return True

    def held_parts(self) -> int:
        """How many parts are on disk."""
        return sum(self._held(i) for i in range(self.parts))

    def release(self, keep: int = 0) -> bool:
        """Delete one part of the reserve unless only ``keep`` parts are left; True if that
        freed space."""
        if self.held_parts() <= keep:
            return False
        for i in reversed(range(self.parts)):
            try:
                self._part(i).unlink()
            except FileNotFoundError:
                continue
            except OSError as exc:
                log.error("could not release the disk reserve %s: %s", self._part(i), exc)
                continue
            log.warning(
                "the disk is full: released %s of the disk reserve (%s) to finish a "
                "delete, a run's end or a start-up write",
                format_bytes(self.part_bytes),
                self._part(i).name,
            )
            return True
        return False
