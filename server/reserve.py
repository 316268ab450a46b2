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
    """A file of ``size_bytes`` allocated bytes at ``path``, made and released on demand.

    Args:
        path: the reserve file (on the database's file system).
        size_bytes: how much to hold [bytes] (0: no reserve).
    """

    def __init__(self, path: Path, size_bytes: int) -> None:
        self.path = Path(path)
        self.size_bytes = max(0, int(size_bytes))

    @property
    def held(self) -> bool:
        """Whether the whole reserve is on disk."""
        try:
            return self.size_bytes == 0 or self.path.stat().st_size >= self.size_bytes
        except OSError:
            return False

    def free_bytes(self) -> int:
        """Free space of the file system the reserve is on [bytes]."""
        try:
            return int(shutil.disk_usage(self.path.parent).free)
        except OSError:
            return 0

    def make(self) -> bool:
        """Allocate the reserve (no-op when held); False if the disk has no room for it."""
        if self.held:
            return True
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                try:
                    os.posix_fallocate(fd, 0, self.size_bytes)
                except OSError as exc:  # no fallocate here (or no room): write zeros
                    if exc.errno == errno.ENOSPC:
                        raise
                    block = b"\0" * (1 << 20)
                    left = self.size_bytes
                    while left > 0:
                        left -= os.write(fd, block[: min(left, len(block))])
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, self.path)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            if exc.errno != errno.ENOSPC:
                log.warning("could not make the disk reserve %s: %s", self.path, exc)
            return False
        return True

    def release(self) -> bool:
        """Delete the reserve; True if that freed space (it existed)."""
        try:
            self.path.unlink()
        except FileNotFoundError:
            return False
        except OSError as exc:
            log.error("could not release the disk reserve %s: %s", self.path, exc)
            return False
        log.warning(
            "the disk is full: released the %s reserve (%s) to finish a delete/start-up write",
            format_bytes(self.size_bytes),
            self.path.name,
        )
        return True
