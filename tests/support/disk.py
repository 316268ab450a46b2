"""A small real disk for full-disk tests: a tmpfs of a given size (root only), filled on demand."""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
import time
from pathlib import Path

__all__ = ["fill", "integrity", "mount_tmpfs", "unmount"]


def mount_tmpfs(path: Path, size: str) -> bool:
    """Mount a tmpfs of ``size`` (e.g. ``"4m"``) on ``path``; False where that is not allowed."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    argv = ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)]
    done = subprocess.run(argv, capture_output=True, check=False)
    return done.returncode == 0 and os.path.ismount(path)


def unmount(path: Path) -> None:
    """Unmount ``path``; lazily if it stays busy, so that no mount is ever left behind."""
    for _ in range(20):
        if not os.path.ismount(path):
            return
        subprocess.run(["umount", str(path)], capture_output=True, check=False)
        time.sleep(0.1)
    subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)
    assert not os.path.ismount(path), f"could not unmount {path}"


def fill(disk: Path, name: str = "filler") -> Path:
    """Write a file that takes every free byte of ``disk``; the file."""
    filler = disk / name
    with filler.open("ab", buffering=0) as out:
        for size in (65536, 512, 1):
            with contextlib.suppress(OSError):  # ENOSPC: full at this block size
                while True:
                    out.write(b"\0" * size)
    return filler


def integrity(db: Path) -> str:
    """``PRAGMA integrity_check`` of a database file (connection closed afterwards)."""
    with contextlib.closing(sqlite3.connect(db)) as conn:
        return str(conn.execute("PRAGMA integrity_check").fetchone()[0])
