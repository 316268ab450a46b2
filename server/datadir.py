"""Whether a command can write where it keeps its data: the start-up check of `serve`, and
of every CLI command that writes files (`run --out`, `study`, `reproduce`)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from server.settings import DB_FILE

__all__ = ["data_dir_problem", "output_dir_problem"]


def data_dir_problem(data_dir: Path) -> str | None:
    """Why runs cannot be stored in ``data_dir``, and how to fix it; None when they can.

    Creates the directory when missing, writes and removes a probe file in it, and checks
    that an existing database (and its WAL files) can be read and written. A directory
    this process may not write to, such as a root-owned host directory bind-mounted on a
    container's ``/data``, is reported here instead of as SQLite's "unable to open
    database file" in the middle of the application's start-up.
    """
    found = _problem(data_dir, DB_FILE)
    if found is None:
        return None
    path, what, chown = found
    return (
        f"cannot store runs in the data directory {path}: {what}. Fix: make it "
        f"writable for this user ({chown}; in a container DIR is the host directory "
        "mounted there), choose another with --data or PA10_SERVO_DATA, or, in a "
        "container, use a named volume instead of a host directory (-v pa10-data:/data)."
    )


def output_dir_problem(out_dir: Path, purpose: str, database: str | None = None) -> str | None:
    """Why a CLI command cannot write its files into ``out_dir`` (``--out``); None if it can.

    The same check as :func:`data_dir_problem` (the folder is created when missing).

    Args:
        purpose: what the command writes there, e.g. ``"write the study's files into"``.
        database: the SQLite file the command keeps there (its files checked), or None.
    """
    found = _problem(out_dir, database)
    if found is None:
        return None
    path, what, chown = found
    return (
        f"cannot {purpose} the folder {path}: {what}. Fix: make it writable for "
        f"this user ({chown}) or choose another with --out."
    )


def _problem(directory: Path, database: str | None) -> tuple[Path, str, str] | None:
    """Create the directory, write a probe file in it and check the database's files.

    Returns:
        None when all of it works, else (the directory, what failed with who owns the
        directory and who we are, the chown that fixes it).
    """
    path = directory.expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path, prefix=".write-check-"):
            pass
        for db in sorted(path.glob(database + "*")) if database else ():
            if not os.access(db, os.R_OK | os.W_OK):
                raise PermissionError(13, "Permission denied", str(db))
    except OSError as exc:
        return path, *_explain(path, exc, database)
    return None


def _explain(path: Path, exc: OSError, database: str | None) -> tuple[str, str]:
    """What failed, who owns the directory and who we are; the chown that fixes it."""
    what = exc.strerror or str(exc)
    if database and exc.filename and Path(exc.filename).name.startswith(database):
        what += f" ({exc.filename})"
    for existing in (path, *path.parents):  # the nearest one this user can see
        try:
            st = existing.stat()
        except OSError:
            continue
        what += f"; {existing} belongs to uid {st.st_uid} (mode {st.st_mode & 0o777:o})"
        break
    chown = "giving it to this user"
    if hasattr(os, "getuid"):
        what += f" and pa10-servo runs as uid {os.getuid()}"
        chown = f"sudo chown -R {os.getuid()}:{os.getgid()} DIR"
    return what, chown
