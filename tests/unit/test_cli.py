"""The ``pa10-servo run`` command, as a user runs it."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from server.cli import main
from server.sim.columns import sample_columns
from server.sim.config import PRESETS, preset


def pa10(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_run_writes_csv_and_sidecar(tmp_path: Path) -> None:
    out = pa10(
        "run",
        "--preset",
        "case3",
        "--set",
        "feature_source=projection",
        "--set",
        "duration_s=2",
        "--out",
        "run.csv",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    with (tmp_path / "run.csv").open() as f:
        rows = list(csv.reader(f))
    expected = sample_columns(preset("case3"))
    assert rows[0] == expected
    assert len(rows) - 1 == round(2 / 0.034)
    side = json.loads((tmp_path / "run.json").read_text())
    assert side["status"] == "finished"
    assert side["config"]["alpha"] == [0.0, 2e-05, 1.0]
    assert side["summary"]["n_samples"] == len(rows) - 1
    assert side["units"]["theta_2_deg"] == "deg"
    summary = json.loads(out.stdout)
    assert summary["status"] == "finished"
    assert set(summary["motion_share"]) == {"s2", "w1"}


def test_bad_override_names_the_field_and_fails(tmp_path: Path) -> None:
    out = pa10("run", "--set", "gain=-1", "--set", "alpha=[0,-1,0]", cwd=tmp_path)
    assert out.returncode == 2
    assert "gain" in out.stderr and "alpha.1" in out.stderr
    assert not list(tmp_path.iterdir())
    out = pa10("run", "--preset", "case9", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.startswith("error: unknown preset 'case9': use one of case1,"), out.stderr


def test_run_help_names_every_built_in_preset(tmp_path: Path) -> None:
    out = pa10("run", "--help", cwd=tmp_path)
    assert out.returncode == 0
    text = " ".join(out.stdout.split())
    assert all(name in text for name in PRESETS), text


def test_serve_refuses_a_taken_port_and_names_it(tmp_path: Path) -> None:
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        for flag in ("--viser-port", "--port"):
            other = "--port" if flag == "--viser-port" else "--viser-port"
            out = pa10("serve", flag, str(port), other, "0", "--data", "d", cwd=tmp_path)
            assert out.returncode == 2
            assert f"127.0.0.1:{port} is not free" in out.stderr
            assert ("live view" in out.stderr) == (flag == "--viser-port")


def test_serve_says_where_it_listens_and_stores_its_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import uvicorn

    import server.app

    served: list[object] = []
    monkeypatch.setattr(server.app, "create_app", lambda settings, view_factory: "app")
    monkeypatch.setattr(uvicorn, "run", lambda app, **kwargs: served.append(app))
    data = tmp_path / "store"
    assert main(["serve", "--port", "0", "--no-view", "--data", str(data)]) == 0
    assert served == ["app"]
    err = capsys.readouterr().err
    assert "dashboard on http://127.0.0.1:0/" in err
    assert f"runs stored in {data / 'runs.sqlite3'}" in err


def test_run_with_a_baseline_method_says_which_ran(tmp_path: Path) -> None:
    out = pa10(
        "run",
        "--set",
        "method=adaptive_gradient_projection",
        "--set",
        "k_H_deg2=2.5",
        "--set",
        "feature_source=projection",
        "--set",
        "duration_s=1",
        "--quiet",
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    line = json.loads(out.stdout.strip().splitlines()[-1])
    assert line["status"] == "finished" and line["method"] == "adaptive_gradient_projection"
    assert line["oracle"] is False
    bad = pa10("run", "--set", "method=nope", cwd=tmp_path)
    assert bad.returncode != 0 and "method" in bad.stderr
    helptext = pa10("run", "--help", cwd=tmp_path).stdout
    assert "calibrated_ibvs" in helptext
