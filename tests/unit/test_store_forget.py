"""The store's forget hook: every delete, and every change of a run or study after the
fact, tells the subscribers (the server's caches of stored runs) once it is committed."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from server.store import RunStore, StudyStatus

COLS = ["k", "t_s", "e_u_px"]


def _ended(store: RunStore, **kw: object) -> str:
    run_id = store.create_run({"gain": 0.5}, status="running", **kw)  # type: ignore[arg-type]
    store.set_columns(run_id, COLS)
    store.append_samples(run_id, 0, np.zeros((50, len(COLS))))
    store.finish_run(run_id, "finished")
    return run_id


def _study(store: RunStore, n_runs: int = 2) -> tuple[str, list[str]]:
    study_id = "ab" * 16
    points = [{"index": i} for i in range(n_runs)]
    store.create_study(study_id, "t", {"name": "t"}, backend="local", points=points)
    runs = [_ended(store, study_id=study_id, study_point=p) for p in points]
    return study_id, runs


def test_deletes_ends_and_a_studys_changes_are_heard_and_nothing_else(tmp_path: Path) -> None:
    heard: list[str] = []
    store = RunStore(tmp_path / "runs.db", forget_hooks=(heard.append,))
    # writes after which nothing stored of a run has changed that a cache could hold
    run_id = store.create_run({"gain": 0.5})
    store.mark_running(run_id)
    store.set_columns(run_id, COLS)
    store.append_samples(run_id, 0, np.zeros((3, len(COLS))))
    store.append_event(run_id, 0.1, "started")
    store.save_preset("p", "", {"gain": 0.5})
    assert store.delete_preset("p")
    assert heard == []
    store.finish_run(run_id, "stopped", "asked")  # its end and summary are new
    assert heard == [run_id]
    assert store.delete_run(run_id) and heard == [run_id, run_id]
    assert not store.delete_run(run_id) and heard == [run_id, run_id]  # nothing to forget
    heard.clear()
    study_id, runs = _study(store)
    assert heard == runs  # their ends
    heard.clear()
    store.set_study_status(study_id, StudyStatus.QUEUED)  # a resume: its figures are stale
    store.set_study_status(study_id, StudyStatus.FINISHED)
    assert heard == [study_id, study_id]
    heard.clear()
    assert store.delete_study(study_id)
    assert heard == [study_id, *runs]
    heard.clear()
    active = [store.create_run({}), store.create_run({}, status="running")]
    store.create_study("cd" * 16, "t", {}, backend="local", points=[])
    assert store.mark_interrupted() == active and heard == active
    assert store.mark_studies_interrupted() == ["cd" * 16] and heard == [*active, "cd" * 16]
    store.close()


def test_a_delete_is_heard_once_the_run_is_hidden_and_before_its_samples_go(
    tmp_path: Path,
) -> None:
    path = tmp_path / "runs.db"
    store = RunStore(path)
    run_id = _ended(store)
    seen: list[tuple[bool, int]] = []

    def hook(forgotten: str) -> None:  # may read and write the store: its lock is free
        samples = sqlite3.connect(path).execute("SELECT COUNT(*) FROM samples").fetchone()[0]
        seen.append((store.get_run(forgotten) is None, samples))
        store.append_event(store.create_run({}), None, "heard")

    store.add_forget_hook(hook)
    assert store.delete_run(run_id)
    assert seen == [(True, 50)]
    assert store.get_run(run_id) is None
    store.close()


def test_a_reopened_store_tells_its_hooks_about_the_deletes_it_finishes(tmp_path: Path) -> None:
    path = tmp_path / "runs.db"
    with RunStore(path) as store:
        run_id, kept = _ended(store), _ended(store)
    with sqlite3.connect(path) as db:  # what a delete cut short by a crash left behind
        db.execute("UPDATE runs SET deleting_at = ? WHERE id = ?", ("2025", run_id))
    heard: list[str] = []
    with RunStore(path, forget_hooks=(heard.append,)) as again:
        assert heard == [run_id]
        assert again.get_run(run_id) is None and again.get_run(kept) is not None


def test_a_failing_hook_fails_no_write_and_the_other_hooks_still_hear(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    def broken(forgotten: str) -> None:
        raise RuntimeError("a broken cache")

    heard: list[str] = []
    with RunStore(tmp_path / "runs.db", forget_hooks=(broken, heard.append)) as store:
        run_id = _ended(store)
        assert store.delete_run(run_id)
        assert heard == [run_id, run_id] and store.get_run(run_id) is None
    assert "a forget hook failed" in caplog.text
