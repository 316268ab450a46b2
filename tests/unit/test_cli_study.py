"""``pa10-servo study``: runs a spec on the local backend and writes its files; refusals."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from server.cli import main
from server.store import RunStore, StudyStatus

SPEC = {
    "name": "cli sweep",
    "base": {"preset": "case3", "overrides": {"feature_source": "projection", "duration_s": 1.36}},
    "grid": {"alpha.1": [0, 2e-4], "gain": [0.05, 0.1]},
    "figures": [{"name": "heatmap", "metric": "motion_share.s2"}, {"name": "lines", "x": "gain"}],
}


def test_a_study_writes_its_table_figures_and_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(SPEC), encoding="utf-8")
    out = tmp_path / "out"
    code = main(["study", str(spec), "--out", str(out), "--workers", "2", "--quiet"])
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0, line
    assert line["status"] == "finished" and line["n_runs"] == 4 and line["finished"] == 4
    rows = list(csv.DictReader((out / "table.csv").open(encoding="utf-8")))
    assert [(r["alpha.1 [deg²]"], r["gain [-]"]) for r in rows] == [
        ("0", "0.05"),
        ("0", "0.1"),
        ("0.0002", "0.05"),
        ("0.0002", "0.1"),
    ]
    assert all(r["status"] == "finished" and r["motion_share.s2 [-]"] for r in rows)
    # counts are written as counts (40 cycles, not 40.0)
    assert {(r["n_samples [-]"], r["dropped_cycles [-]"]) for r in rows} == {("40", "0")}
    doc = json.loads((out / "study.json").read_text(encoding="utf-8"))
    assert doc["format"] == "pa10-servo.study.v1" and doc["status"] == "finished"
    assert len(doc["figures"]) == 2 and not doc["figure_problems"]
    for name in doc["figures"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(doc["runs"]) == 4
    first = out / doc["runs"][0]
    sidecar = json.loads(first.with_suffix(".json").read_text(encoding="utf-8"))
    assert sidecar["study_id"] == line["study_id"] and sidecar["study_point"]["index"] == 0
    assert sidecar["n_samples"] == 40 and first.read_text().startswith("k,t_s,")


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"grid": {"gain": [0.05, 9.0]}}, "grid.gain: point 1 (gain=9.0)"),
        ({"grid": {"nope": [1]}}, "unknown field 'nope'"),
        ({"grid": {"gain": [0.05] * 101, "rho": [0.5] * 100}}, "10,100 runs"),
    ],
)
def test_an_invalid_study_is_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: dict, needle: str
) -> None:
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({**SPEC, **change, "figures": []}), encoding="utf-8")
    code = main(["study", str(spec), "--out", str(tmp_path / "out"), "--quiet"])
    assert code == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing written


def test_an_interrupted_study_resumes_from_the_cli_running_only_what_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({**SPEC, "figures": []}), encoding="utf-8")
    out = tmp_path / "out"
    assert main(["study", str(spec), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    study_id = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["study_id"]
    # what a crash (kill -9) of the CLI halfway leaves: two points without a run, the
    # study still marked running
    with RunStore(out / "study.sqlite3") as store:
        runs = store.study_runs(study_id)
        for run in runs[2:]:
            assert store.delete_run(run.id)
        store.set_study_status(study_id, StudyStatus.RUNNING)
    (out / "table.csv").unlink()

    code = main(["study", "resume", "--out", str(out), "--workers", "2", "--quiet"])
    captured = capsys.readouterr()
    line = json.loads(captured.out.strip().splitlines()[-1])
    assert code == 0, captured.err
    assert f"({study_id}): 2 of 4 runs on 2 worker(s)" in captured.err
    assert (line["study_id"], line["status"], line["finished"]) == (study_id, "finished", 4)
    with RunStore(out / "study.sqlite3") as store:
        again = store.study_runs(study_id)
    assert [r.id for r in again[:2]] == [r.id for r in runs[:2]]  # the finished ones kept
    assert len(again) == 4 and all(r.status == "finished" for r in again)
    assert len(list(csv.DictReader((out / "table.csv").open(encoding="utf-8")))) == 4
    # nothing left to do: it says so and changes nothing
    assert main(["study", "resume", study_id, "--out", str(out), "--quiet"]) == 0
    assert "0 of 4 runs" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["study", "resume"], "study resume needs --out DIR"),
        (["study", "resume", "--out", "{tmp}"], "no study to resume in"),
        (["study", "resume", "f" * 32, "--out", "{out}"], f"no study {'f' * 32} in"),
        (["study", "{tmp}/spec.json", "f" * 32], "goes with study resume only"),
    ],
    ids=["no-out", "no-store", "unknown-id", "id-without-resume"],
)
def test_study_resume_refusals_say_why(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    out = tmp_path / "out"
    with RunStore(out / "study.sqlite3"):
        pass  # an empty study store
    args = [a.format(tmp=tmp_path, out=out) for a in argv]
    assert main(args) == 2
    assert needle in capsys.readouterr().err
