"""The ray backend on a local Ray instance (2 CPUs, no dashboard): the same study gives the
same numbers as on the local backend, and each run is an ordinary stored run; a Ray worker
killed (kill -9) mid-study fails its run with the reason and the other runs finish."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from server.manager import RunManager
from server.sim.types import RunStatus
from server.store import RunStore, StudyStatus
from server.studies.service import StudyService
from server.studies.spec import StudySpec

pytest.importorskip("ray")
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

TIMING = {"wall_time_s", "cycles_per_wall_s", "reason"}
SPEC = {
    "name": "ray-vs-local",
    "base": {
        "preset": "case3",
        "overrides": {"feature_source": "projection", "duration_s": 1.0, "noise_px": 0.5},
    },
    "grid": {"gain": [0.05, 0.1]},
    "repeats": 2,
}


def run(service: StudyService, backend: str) -> tuple[str, StudyStatus]:
    study_id, n = service.create(StudySpec.model_validate(SPEC), backend)  # type: ignore[arg-type]
    assert n == 4
    deadline = time.monotonic() + 600.0  # a local Ray instance takes a while to start
    while service.is_active(study_id):
        assert time.monotonic() < deadline, f"the {backend} study did not end"
        time.sleep(0.1)
    return study_id, service.get(study_id).status


def test_local_and_ray_give_the_same_numbers(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs.sqlite3")
    manager = RunManager(store, max_parallel=2)
    manager.start()
    service = StudyService(store, manager, ray_cpus=2)
    service.start()
    try:
        local_id, local_status = run(service, "local")
        ray_id, ray_status = run(service, "ray")
        assert local_status is ray_status is StudyStatus.FINISHED
        assert service.get(ray_id).backend == "ray"
        runs = store.study_runs(ray_id)
        assert len(runs) == 4 and all(r.status is RunStatus.FINISHED for r in runs)
        assert all(r.n_samples == 29 and r.columns for r in runs)  # rows stored, as any run
        local, ray = service.table(local_id), service.table(ray_id)
        assert local.metrics == ray.metrics
        compare = [c.name for c in local.columns if c.name not in TIMING | {"run_id"}]
        for a, b in zip(local.rows, ray.rows, strict=True):
            row_a = dict(zip([c.name for c in local.columns], a, strict=True))
            row_b = dict(zip([c.name for c in ray.columns], b, strict=True))
            assert {k: row_a[k] for k in compare} == {k: row_b[k] for k in compare}
        # the Ray instance outlives the study thread that started it: a second study runs
        again_id, again_status = run(service, "ray")
        assert again_status is StudyStatus.FINISHED
        assert service.table(again_id).column("final_error_px") == ray.column("final_error_px")
        seeds = local.column("seed")
        assert seeds == [0, 1, 0, 1]  # repeats differ in their noise
        assert local.column("final_error_px")[0] != local.column("final_error_px")[1]
    finally:
        service.shutdown()
        manager.shutdown()
        store.close()


def _busy_workers(raylet: int | None) -> list[int]:
    """This Ray instance's worker processes that are running a task (``ray::ray_run``)."""
    from server.studies.ray_backend import _children

    busy = []
    for pid in _children(raylet):
        try:
            title = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]
        except OSError:  # it ended meanwhile
            continue
        if title.startswith(b"ray::ray_run"):
            busy.append(pid)
    return busy


def test_a_ray_worker_killed_mid_study_fails_its_run_and_the_study_goes_on(
    tmp_path: Path,
) -> None:
    store = RunStore(tmp_path / "runs.sqlite3")
    manager = RunManager(store, max_parallel=2)
    manager.start()
    service = StudyService(store, manager, ray_cpus=2)
    service.start()
    base = {"preset": "case3", "overrides": {"feature_source": "projection"}}
    # run 0 lasts ~100,000 cycles (a minute or more); runs 1 and 2 a few, one after another
    # on the other CPU: once they have ended, run 0's is the one busy worker
    durations = [{"duration_s": 3600.0}, {"duration_s": 0.34}, {"duration_s": 0.68}]
    raw = {"name": "kill", "base": base, "runs": durations}
    try:
        study_id, _ = service.create(StudySpec.model_validate(raw), "ray")

        def ended(index: int) -> bool:
            runs = store.study_runs(study_id)
            return any(
                r.status.terminal and (r.study_point or {}).get("index") == index for r in runs
            )

        deadline = time.monotonic() + 600.0  # a local Ray instance takes a while to start
        while not (ended(1) and ended(2)):
            assert time.monotonic() < deadline, "the short runs did not end"
            time.sleep(0.1)
        assert not ended(0), "the long run ended before it could be killed"
        raylet = service._ray._raylet_pid()  # type: ignore[union-attr]
        while len(busy := _busy_workers(raylet)) != 1:
            assert time.monotonic() < deadline, f"no single busy Ray worker: {busy}"
            time.sleep(0.1)
        os.kill(busy[0], signal.SIGKILL)
        while service.is_active(study_id):
            assert time.monotonic() < deadline, "the study did not end after the kill"
            time.sleep(0.1)
        record = service.get(study_id)
        assert (record.status, record.reason) == (StudyStatus.FINISHED, "1 of 3 runs failed")
        runs = {(r.study_point or {})["index"]: r for r in store.study_runs(study_id)}
        assert runs[0].status is RunStatus.FAILED
        assert runs[0].reason is not None and runs[0].reason.startswith("worker process died")
        assert runs[1].status is runs[2].status is RunStatus.FINISHED
        assert runs[1].n_samples == 10 and runs[2].n_samples == 20
    finally:
        service.shutdown()
        manager.shutdown()
        store.close()
