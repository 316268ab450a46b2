"""Whether the server can keep its runs in the data directory: the start-up check of `serve`."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from server.settings import DB_FILE

__all__ = ["data_dir_problem"]


def data_dir_problem(data_dir: Path) -> str | None:
    """Why runs cannot be stored in ``data_dir``, and how to fix it; None when they can.

    Creates the directory when missing, writes and removes a probe file in it, and checks
    that an existing database (and its WAL files) can be read and written. A directory
    this process may not write to, such as a root-owned host directory bind-mounted on a
    container's ``/data``, is reported here instead of as SQLite's "unable to open
    database file" in the middle of the application's start-up.
    """
    path = data_dir.expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path, prefix=".write-check-"):
            pass
        for db in sorted(path.glob(DB_FILE + "*")):
            if not os.access(db, os.R_OK | os.W_OK):
                raise PermissionError(13, "Permission denied", str(db))
    except OSError as exc:
        return _explain(path, exc)
    return None


def _explain(path: Path, exc: OSError) -> str:
    """The error message: what failed, who owns the directory, who we are, and the fixes."""
    what = exc.strerror or str(exc)
    if exc.filename and Path(exc.filename).name.startswith(DB_FILE):
        what += f" ({exc.filename})"
    facts = ""
    for existing in (path, *path.parents):  # the nearest one this user can see
        try:
            st = existing.stat()
        except OSError:
            continue
        facts = f"; {existing} belongs to uid {st.st_uid} (mode {st.st_mode & 0o777:o})"
        break
    chown = "giving it to this user"
    if hasattr(os, "getuid"):
        facts += f" and this server runs as uid {os.getuid()}"
        chown = f"sudo chown -R {os.getuid()}:{os.getgid()} DIR"
    return (
        f"cannot store runs in the data directory {path}: {what}{facts}. Fix: make it "
        f"writable for this user ({chown}; in a container DIR is the host directory "
        "mounted there), choose another with --data or PA10_SERVO_DATA, or, in a "
        "container, use a named volume instead of a host directory (-v pa10-data:/data)."
    )
