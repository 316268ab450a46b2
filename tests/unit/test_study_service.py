"""The study service on the local backend: runs through the real run manager, the study's
record and its runs, cancel mid-study, shutdown mid-study then resume, delete."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from server.manager import RunManager
from server.sim.config import RunConfig
from server.sim.types import RunStatus
from server.store import RunStore, StudyStatus
from server.studies.service import StudyNotActive, StudyService, StudyStillActive
from server.studies.spec import StudySpec
from tests.support.live_server import wait_for

BASE = {"preset": "case3", "overrides": {"feature_source": "projection", "duration_s": 0.34}}
TIMEOUT_S = 120.0
"""The safety timeout of the waits: only a hang reaches it, never a busy machine."""
LONG_S = 3600.0  # fast runs of ~10^5 cycles: still running while a test looks and acts


class Stack:
    """A store, a started manager and a started study service on one database file."""

    def __init__(self, path: Path, max_parallel: int = 2) -> None:
        self.store = RunStore(path)
        self.manager = RunManager(self.store, max_parallel=max_parallel, flush_every_s=0.05)
        self.manager.start()
        self.studies = StudyService(self.store, self.manager)
        self.studies.start()

    def close(self) -> None:
        # safety bounds: a run left to its worker past them would be stored 'interrupted'
        self.studies.shutdown(TIMEOUT_S)
        self.manager.shutdown(TIMEOUT_S)
        self.store.close()

    def wait_done(self, study_id: str) -> StudyStatus:
        wait_for(lambda: not self.studies.is_active(study_id), TIMEOUT_S, f"study {study_id}")
        return self.studies.get(study_id).status


def three_gains_of_p() -> StudySpec:
    """A study of three gains on the saved preset ``p`` (its length set by the test)."""
    return StudySpec.model_validate(
        {"name": "t", "base": {"preset": "p"}, "grid": {"gain": [0.05, 0.06, 0.07]}}
    )


def wait_fed(s: Stack, study_id: str, *, running: int, queued: int) -> None:
    """Wait until the store holds ``running`` running and ``queued`` queued runs of the
    study (a run is queued in the store from its submission until a worker takes it, so
    "one queued" alone can still be the first run, before it starts)."""

    def fed() -> bool:
        progress = s.studies.progress(study_id)
        return (progress["running"], progress["queued"]) == (running, queued)

    wait_for(fed, TIMEOUT_S, f"{running} running and {queued} queued runs of {study_id}")


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = Stack(tmp_path / "runs.sqlite3")
    yield s
    s.close()


def spec(**kw: Any) -> StudySpec:
    return StudySpec.model_validate({"name": "t", "base": BASE, **kw})


class Recorder:
    """Every status change the manager reports, in order: ``(run_id, status)``."""

    def __init__(self, manager: RunManager) -> None:
        self.changes: list[tuple[str, RunStatus]] = []
        manager.subscribe(lambda run_id, status: self.changes.append((run_id, status)))

    def queued(self) -> list[str]:
        """The runs submitted (stored ``queued``) since this recorder was made."""
        return [run_id for run_id, status in self.changes if status is RunStatus.QUEUED]


def save_preset(store: RunStore, name: str, duration_s: float) -> None:
    """(Re)save a projection CASE 3 preset of this duration."""
    from server.sim.config import PRESETS

    config = PRESETS["case3"][1].model_dump(mode="json")
    config |= {"feature_source": "projection", "duration_s": duration_s}
    store.delete_preset(name)
    store.save_preset(name, "case3 by projection", config)


def by_index(store: RunStore, study_id: str) -> dict[int, Any]:
    return {(r.study_point or {})["index"]: r for r in store.study_runs(study_id)}


def test_a_local_study_runs_every_point_as_an_ordinary_run(stack: Stack) -> None:
    study_id, n = stack.studies.create(spec(grid={"gain": [0.05, 0.1]}, repeats=2))
    assert n == 4
    assert stack.wait_done(study_id) is StudyStatus.FINISHED
    runs = stack.store.study_runs(study_id)
    assert len(runs) == 4 and all(r.status is RunStatus.FINISHED for r in runs)
    assert sorted(r.study_point["index"] for r in runs) == [0, 1, 2, 3]  # type: ignore[index]
    assert {r.id for r in stack.store.list_runs(study_id=study_id)} == {r.id for r in runs}
    by_index = {r.study_point["index"]: r for r in runs}  # type: ignore[index]
    assert by_index[2].config["gain"] == 0.1 and by_index[3].config["seed"] == 1
    progress = stack.studies.progress(study_id)
    assert progress["done"] == progress["finished"] == 4 and progress["pending"] == 0
    table = stack.studies.table(study_id)
    assert table.parameters == ["gain"]
    assert table.column("gain") == [0.05, 0.05, 0.1, 0.1]
    assert table.column("repeat") == [0, 1, 0, 1]
    assert all(v is not None for v in table.column("final_error_px"))
    header = table.to_csv().splitlines()[0]
    assert "gain [-]" in header and "final_error_px [px]" in header
    assert "joint_ranges.w1.max_excursion_deg [deg]" in header


def test_a_study_moves_on_when_its_runs_end_not_when_it_polls(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from server.studies import service

    monkeypatch.setattr(service, "POLL_S", 3600.0)  # no look that nothing asked for
    s = Stack(tmp_path / "runs.sqlite3", max_parallel=1)
    try:
        study_id, n = s.studies.create(spec(grid={"gain": [0.05, 0.06, 0.07]}))
        assert s.wait_done(study_id) is StudyStatus.FINISHED  # after its last run, at once
        assert [r.status for r in s.store.study_runs(study_id)] == [RunStatus.FINISHED] * n
    finally:
        s.close()


def test_a_study_keeps_one_run_queued_behind_its_workers(tmp_path: Path) -> None:
    from server.sim.config import PRESETS

    s = Stack(tmp_path / "runs.sqlite3", max_parallel=1)
    try:
        save_preset(s.store, "p", LONG_S)
        study_id, n = s.studies.create(three_gains_of_p())
        # one run on the one worker, the next waiting in the manager's queue, no third
        wait_fed(s, study_id, running=1, queued=1)
        assert s.manager.counts() == {"queued": 1, "running": 1, "running_realtime": 0}
        runs = by_index(s.store, study_id)
        assert runs[0].status is RunStatus.RUNNING and runs[1].status is RunStatus.QUEUED
        assert 2 not in runs and s.studies.progress(study_id)["pending"] == 1
        # a realtime run has a worker of its own: the study's queued run does not hold it up
        live = PRESETS["case3"][1].model_dump(mode="json") | {
            "pace": "realtime",
            "feature_source": "projection",
        }
        live_id = s.manager.submit(RunConfig.model_validate(live))
        wait_for(lambda: s.manager.counts()["running_realtime"] == 1, TIMEOUT_S, "the realtime run")
        assert s.manager.counts()["queued"] == 1 and s.manager.is_active(runs[1].id)
        s.manager.stop(live_id)
        wait_for(lambda: not s.manager.is_active(live_id), TIMEOUT_S, "the realtime run's end")

        # cancel: the queued run is stopped as well as the running one, nothing stays active
        assert s.studies.cancel(study_id) is StudyStatus.CANCELLED
        assert s.manager.counts() == {"queued": 0, "running": 0, "running_realtime": 0}
        runs = by_index(s.store, study_id)
        assert not any(s.manager.is_active(r.id) for r in runs.values())
        assert (runs[0].status, runs[0].reason) == (RunStatus.STOPPED, "stopped by request")
        assert (runs[1].status, runs[1].reason) == (RunStatus.STOPPED, "stopped before it started")
        progress = s.studies.progress(study_id)
        assert (progress["stopped"], progress["pending"], progress["total"]) == (2, 1, n)
        assert progress["done"] + progress["pending"] == n

        # resume (the preset is made short: resume expands the spec again) runs every
        # point once: the two stopped and the one never submitted
        save_preset(s.store, "p", 0.34)
        recorder = Recorder(s.manager)
        assert s.studies.resume(study_id) == n
        assert s.wait_done(study_id) is StudyStatus.FINISHED
        runs = by_index(s.store, study_id)
        assert sorted(runs) == [0, 1, 2] and len(s.store.study_runs(study_id)) == n
        assert all(r.status is RunStatus.FINISHED for r in runs.values())
        assert sorted(recorder.queued()) == sorted(r.id for r in runs.values())
    finally:
        s.close()


def test_two_studies_take_turns_at_the_queue(tmp_path: Path) -> None:
    s = Stack(tmp_path / "runs.sqlite3", max_parallel=1)
    try:
        save_preset(s.store, "p", LONG_S)
        first, _ = s.studies.create(three_gains_of_p())
        wait_fed(s, first, running=1, queued=1)
        second, _ = s.studies.create(three_gains_of_p())
        wait_fed(s, second, running=0, queued=2)
        assert s.manager.counts() == {"queued": 3, "running": 1, "running_realtime": 0}
        a, b = by_index(s.store, first), by_index(s.store, second)
        assert sorted(a) == sorted(b) == [0, 1]  # at most max_parallel + 1 each
        s.manager.stop(a[0].id)  # the first study's queued run was first in the queue

        def fed_again() -> bool:  # its second run took the worker, its third is queued
            runs = by_index(s.store, first)
            return runs[1].status is RunStatus.RUNNING and 2 in runs

        wait_for(fed_again, TIMEOUT_S, "the first study's second run and third")
        a = by_index(s.store, first)
        assert a[2].status is RunStatus.QUEUED  # behind the second study's two
        s.manager.stop(a[1].id)  # now the second study's run goes, before the first's third
        wait_for(lambda: s.studies.progress(second)["running"] == 1, TIMEOUT_S, "the second's run")
        assert by_index(s.store, second)[0].status is RunStatus.RUNNING
        assert by_index(s.store, first)[2].status is RunStatus.QUEUED
        assert s.studies.cancel(first) is StudyStatus.CANCELLED
        assert s.studies.cancel(second) is StudyStatus.CANCELLED
        assert s.manager.counts() == {"queued": 0, "running": 0, "running_realtime": 0}
    finally:
        s.close()


def test_cancel_mid_study_stops_the_runs_under_way(tmp_path: Path) -> None:
    s = Stack(tmp_path / "runs.sqlite3", max_parallel=1)
    try:
        long = {**BASE, "overrides": {"feature_source": "projection", "duration_s": 600.0}}
        raw = {"name": "t", "base": long, "grid": {"gain": [0.05, 0.06, 0.07]}}
        study_id, _ = s.studies.create(StudySpec.model_validate(raw))
        wait_fed(s, study_id, running=1, queued=1)
        assert s.studies.cancel(study_id) is StudyStatus.CANCELLED
        record = s.studies.get(study_id)
        assert record.reason == "cancelled by request"
        runs = s.store.study_runs(study_id)
        assert [r.status for r in runs] == [RunStatus.STOPPED] * 2  # running and queued
        assert s.studies.progress(study_id)["pending"] == 1  # the third never submitted
        with pytest.raises(StudyNotActive):
            s.studies.cancel(study_id)
    finally:
        s.close()


def test_shutdown_mid_study_then_resume_runs_only_what_is_missing(tmp_path: Path) -> None:
    db = tmp_path / "runs.sqlite3"
    first = Stack(db, max_parallel=1)
    # two short points, then three of the preset's long runs: the server stops with two
    # finished and the third running (with short runs only, those under way when it was
    # told to stop could end first: on a loaded machine all of them)
    save_preset(first.store, "p", LONG_S)
    gains = [0.04, 0.05, 0.06, 0.07, 0.08]
    points = [{"gain": g, **({"duration_s": 0.34} if i < 2 else {})} for i, g in enumerate(gains)]
    raw = {"name": "t", "base": {"preset": "p"}, "runs": points}
    study_id, n = first.studies.create(StudySpec.model_validate(raw))

    def two_ended_one_running() -> bool:
        progress = first.studies.progress(study_id)
        return (progress["finished"], progress["running"]) == (2, 1)

    wait_for(two_ended_one_running, TIMEOUT_S, "two runs finished and the third running")
    first.close()  # the server stops mid-study
    second = Stack(db, max_parallel=1)
    try:
        record = second.studies.get(study_id)
        assert record.status is StudyStatus.INTERRUPTED
        before = {
            r.study_point["index"]: r.id  # type: ignore[index]
            for r in second.store.study_runs(study_id)
            if r.status is RunStatus.FINISHED
        }
        assert sorted(before) == [0, 1]
        save_preset(second.store, "p", 0.34)  # resume expands the spec again: short runs
        recorder = Recorder(second.manager)
        again = second.studies.resume(study_id)
        assert again == n - len(before)
        assert second.wait_done(study_id) is StudyStatus.FINISHED
        runs = second.store.study_runs(study_id)
        assert len(runs) == n and all(r.status is RunStatus.FINISHED for r in runs)
        after = {r.study_point["index"]: r.id for r in runs}  # type: ignore[index]
        assert all(after[i] == rid for i, rid in before.items())  # finished runs kept as they were
        resumed = {i: rid for i, rid in after.items() if i not in before}
        assert sorted(recorder.queued()) == sorted(resumed.values())  # each point run once
        assert second.studies.resume(study_id) == 0  # nothing is missing now
    finally:
        second.close()


def test_shutdown_stops_the_queued_run_too_and_resume_runs_its_point(tmp_path: Path) -> None:
    db = tmp_path / "runs.sqlite3"
    first = Stack(db, max_parallel=1)
    save_preset(first.store, "p", LONG_S)
    study_id, n = first.studies.create(three_gains_of_p())
    wait_fed(first, study_id, running=1, queued=1)
    first.close()
    second = Stack(db, max_parallel=1)
    try:
        assert second.studies.get(study_id).status is StudyStatus.INTERRUPTED
        runs = by_index(second.store, study_id)
        assert (runs[0].status, runs[0].reason) == (
            RunStatus.STOPPED,
            "stopped: the server shut down",
        )
        assert (runs[1].status, runs[1].reason) == (
            RunStatus.STOPPED,
            "stopped: the server shut down before the run started",
        )
        save_preset(second.store, "p", 0.34)  # resume expands the spec again: short runs
        recorder = Recorder(second.manager)
        assert second.studies.resume(study_id) == n
        assert second.wait_done(study_id) is StudyStatus.FINISHED
        runs = by_index(second.store, study_id)
        assert sorted(runs) == [0, 1, 2] and len(second.store.study_runs(study_id)) == n
        assert sorted(recorder.queued()) == sorted(r.id for r in runs.values())
    finally:
        second.close()


def test_delete_removes_the_study_and_its_runs(stack: Stack) -> None:
    long = {**BASE, "overrides": {"feature_source": "projection", "duration_s": 600.0}}
    study_id, _ = stack.studies.create(
        StudySpec.model_validate({"name": "t", "base": long, "grid": {"gain": [0.05]}})
    )
    with pytest.raises(StudyStillActive):
        stack.studies.delete(study_id)
    stack.studies.cancel(study_id)
    run_ids = [r.id for r in stack.store.study_runs(study_id)]
    stack.studies.delete(study_id)
    assert stack.store.get_study(study_id) is None
    assert all(stack.store.get_run(r) is None for r in run_ids)


def test_a_killed_worker_fails_its_run_and_the_study_goes_on(stack: Stack) -> None:
    raw = {
        "name": "t",
        "base": BASE,
        "runs": [{"duration_s": 3600.0}, {"duration_s": 0.34}, {"duration_s": 0.68}],
    }
    study_id, _ = stack.studies.create(StudySpec.model_validate(raw))

    def long_run() -> str | None:
        runs = stack.store.study_runs(study_id)
        return next((r.id for r in runs if (r.study_point or {}).get("index") == 0), None)

    first = wait_for(long_run, TIMEOUT_S, "the long run")
    wait_for(lambda: stack.manager.snapshot(first) is not None, TIMEOUT_S, "the long run to cycle")
    pid = stack.manager._active[first].run.pid
    assert pid is not None and pid != os.getpid()
    os.kill(pid, signal.SIGKILL)
    assert stack.wait_done(study_id) is StudyStatus.FINISHED
    runs = {(r.study_point or {})["index"]: r for r in stack.store.study_runs(study_id)}
    assert runs[0].status is RunStatus.FAILED
    assert runs[0].reason == "worker process died: signal 9 (SIGKILL)"
    assert runs[1].status is runs[2].status is RunStatus.FINISHED
    assert stack.studies.get(study_id).reason == "1 of 3 runs failed"
    # resume does not repeat a failed run unless asked to
    assert stack.studies.resume(study_id) == 0
    assert stack.studies.resume(study_id, retry_failed=True) == 1
    wait_for(lambda: stack.studies.progress(study_id)["running"] == 1, TIMEOUT_S, "the retried run")
    stack.studies.cancel(study_id)


def test_a_study_starts_from_a_saved_preset(stack: Stack) -> None:
    from server.sim.config import PRESETS

    config = PRESETS["case2"][1].model_dump(mode="json") | {"rho": 1.5, "duration_s": 0.34}
    stack.store.save_preset("slow-rho", "case2 with ρ = 1.5", config)
    raw = {"name": "t", "base": {"preset": "slow-rho"}, "grid": {"gain": [0.05]}}
    study_id, _ = stack.studies.create(
        StudySpec.model_validate(
            {**raw, "base": {**raw["base"], "overrides": {"feature_source": "projection"}}}
        )
    )
    assert stack.wait_done(study_id) is StudyStatus.FINISHED
    (run,) = stack.store.study_runs(study_id)
    assert run.preset == "slow-rho" and run.config["rho"] == 1.5
