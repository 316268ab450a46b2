"""The data-directory check of `serve`: a directory the server cannot write is named with a fix."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import uvicorn

import server.app
import server.manager
import server.ports
import server.reproduce
import server.studies.files
import server.studies.service
import server.view
from server.cli import main
from server.datadir import data_dir_problem, output_dir_problem
from server.settings import DB_FILE

NOBODY = 65534
"""An unprivileged uid: the tests run as root in CI, where file permissions do not apply."""

# what `serve`, `study` and `reproduce` import: a child that cannot read the interpreter's
# files finds them already loaded
assert uvicorn and server.app and server.ports and server.view and server.manager
assert server.reproduce and server.studies.files and server.studies.service


def unprivileged(fn: Callable[[], str]) -> str:
    """``fn()`` as a user who cannot write into root's 0755 directories.

    As root: in a forked child that drops to uid/gid ``NOBODY`` (no exec: the modules it
    needs are already imported); as a user: directly.
    """
    if os.geteuid() != 0:
        return fn()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.close(r)
        try:
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            result = fn()
        except BaseException:
            result = "child failed: " + traceback.format_exc()
        os.write(w, result.encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as pipe:
        result = pipe.read().decode()
    os.waitpid(pid, 0)
    return result


@pytest.fixture
def shared_tmp() -> Iterator[Path]:
    """A temporary directory every user can enter (pytest's own ``tmp_path`` is 0700)."""
    path = Path(tempfile.mkdtemp(prefix="pa10-datadir-"))
    path.chmod(0o755)
    yield path
    shutil.rmtree(path, ignore_errors=True)


def locked_dir(tmp_path: Path) -> Path:
    """A directory only its owner may write: root's (as root) or a read-only one (as a user)."""
    locked = tmp_path / "hostdir"
    locked.mkdir()
    locked.chmod(0o755 if os.geteuid() == 0 else 0o555)
    return locked


def test_a_writable_directory_passes_and_a_missing_one_is_created(tmp_path: Path) -> None:
    assert data_dir_problem(tmp_path) is None
    assert data_dir_problem(tmp_path / "new" / "data") is None
    assert (tmp_path / "new" / "data").is_dir()
    assert list((tmp_path / "new" / "data").iterdir()) == []  # the probe file is gone


def test_a_path_that_is_a_file_is_refused_with_the_fixes(tmp_path: Path) -> None:
    (tmp_path / "data").write_text("not a directory")
    problem = data_dir_problem(tmp_path / "data")
    assert problem is not None
    assert str(tmp_path / "data") in problem
    assert "--data" in problem and "PA10_SERVO_DATA" in problem


def test_a_directory_another_user_owns_says_whom_to_chown_it_to(shared_tmp: Path) -> None:
    locked = locked_dir(shared_tmp)
    out = unprivileged(lambda: f"{os.getuid()}\n{data_dir_problem(locked)}")
    uid, problem = out.split("\n", 1)
    assert "Permission denied" in problem and str(locked) in problem, problem
    assert f"chown -R {uid}:" in problem
    assert f"runs as uid {uid}" in problem
    assert f"{locked} belongs to uid {locked.stat().st_uid}" in problem
    assert "-v pa10-data:/data" in problem  # the named-volume way out in a container
    assert list(locked.iterdir()) == []


def test_an_existing_database_it_cannot_write_is_refused(shared_tmp: Path) -> None:
    data = shared_tmp / "data"
    data.mkdir()
    data.chmod(0o777)
    (data / DB_FILE).write_bytes(b"")
    (data / DB_FILE).chmod(0o644 if os.geteuid() == 0 else 0o444)
    problem = unprivileged(lambda: str(data_dir_problem(data)))
    assert f"Permission denied ({data / DB_FILE})" in problem, problem


@pytest.mark.slow
def test_serve_stops_before_starting_and_says_how_to_fix_it(shared_tmp: Path) -> None:
    locked = locked_dir(shared_tmp)

    def serve() -> str:
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["serve", "--no-view", "--port", "0", "--data", str(locked)])
        return f"{code}\n{err.getvalue()}"

    code, stderr = unprivileged(serve).split("\n", 1)
    assert code == "2", stderr
    assert stderr.startswith("error: cannot store runs in the data directory"), stderr
    assert "Traceback" not in stderr and "startup failed" not in stderr
    assert not (locked / DB_FILE).exists()


def test_an_output_folder_it_cannot_write_names_the_folder_and_the_fix(shared_tmp: Path) -> None:
    locked = locked_dir(shared_tmp)
    problem = unprivileged(lambda: str(output_dir_problem(locked / "out", "write the run into")))
    assert problem.startswith(f"cannot write the run into the folder {locked / 'out'}: ")
    assert "Permission denied" in problem and "chown -R" in problem, problem
    assert problem.endswith("or choose another with --out.")
    assert output_dir_problem(shared_tmp / "new", "write the run into") is None


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "what"),
    [
        (["run", "--preset", "case1", "--quiet", "--out", "{dir}/run.csv"], "write the run into"),
        (["study", "{spec}", "--quiet", "--out", "{dir}/study"], "write the study's files into"),
        (["study", "resume", "--quiet", "--out", "{dir}"], "resume the study in"),
        (["reproduce", "--quick", "--quiet", "--out", "{dir}/results"], "write the reproduction"),
    ],
    ids=["run", "study", "study-resume", "reproduce"],
)
def test_every_command_that_writes_refuses_an_unwritable_folder_before_it_starts(
    shared_tmp: Path, argv: list[str], what: str
) -> None:
    locked = locked_dir(shared_tmp)
    spec = shared_tmp / "spec.json"
    base = {"preset": "case1", "overrides": {"feature_source": "projection", "duration_s": 1.0}}
    spec.write_text(json.dumps({"name": "s", "base": base, "grid": {"gain": [0.1]}}))
    spec.chmod(0o644)
    if "resume" in argv:  # an existing study store in a folder the user may not write
        mode = locked.stat().st_mode
        locked.chmod(0o755)
        (locked / "study.sqlite3").write_bytes(b"")
        locked.chmod(mode)
    args = [a.format(dir=locked, spec=spec) for a in argv]

    def command() -> str:
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(args)
        return f"{code}\n{err.getvalue()}"

    code, stderr = unprivileged(command).split("\n", 1)
    assert code == "2", stderr
    assert stderr.startswith(f"error: cannot {what}"), stderr
    assert "Permission denied" in stderr and "--out" in stderr and "Traceback" not in stderr
    assert sorted(p.name for p in locked.iterdir()) == (
        ["study.sqlite3"] if "resume" in argv else []
    )
