"""``pa10-servo study``: runs a spec on the local backend and writes its files; refusals."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from server.cli import main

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
