"""``pa10-servo reproduce --quick`` (projection): the paper's claims hold, and fail when broken."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import core
from server.cli import main
from server.reproduce import reproduce
from server.reproduce.experiment import plan
from server.reproduce.figures import FIGURES
from server.reproduce.metrics import run_metrics
from server.sim.columns import SampleTable, sample_columns
from server.sim.summary import summarize
from server.versions import software_versions

RUN_KEYS = {
    "case1",
    "case2",
    "case3",
    "case1_J0_-1_-10",
    "case1_J0_-5_-5",
    "case2_J0_-1_-10",
    "case2_J0_-5_-5",
}


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    """Run the CLI once: ``reproduce --quick --feature-source projection``."""
    out = tmp_path_factory.mktemp("reproduce")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            ["reproduce", "--out", str(out), "--feature-source", "projection", "--quick", "--quiet"]
        )
    return out, code, buf.getvalue()


def _report(out: Path) -> dict:
    return json.loads((out / "report.json").read_text())


def test_every_claim_holds(quick_out: tuple[Path, int, str]) -> None:
    out, code, stdout = quick_out
    report = _report(out)
    failed = [f"{c['id']}: {c['measured']} [{c['threshold']}]" for c in report["claims"]]
    failed = [f for f, c in zip(failed, report["claims"], strict=True) if c["verdict"] != "PASS"]
    assert not failed, "\n".join(failed)
    assert code == 0 and report["all_passed"]
    ids = {c["id"] for c in report["claims"]}
    assert {
        "case1_s2",
        "case1_spread",
        "case1_direction",
        "case2_w1",
        "case2_spread",
        "case3_middle",
        "case3_limit",
        "case3_range",
        "final_error",
        "jacobian_explains",
    } <= ids
    assert stdout.count("PASS") == len(report["claims"])
    for c in report["claims"]:
        assert c["measured"] and c["threshold"] and c["verdict"] in ("PASS", "FAIL")


def test_the_numbers_behind_the_claims(quick_out: tuple[Path, int, str]) -> None:
    runs = _report(quick_out[0])["runs"]
    assert set(runs) == RUN_KEYS
    # CASE 1 is least-norm: the share follows Ĵ(0)'s entries, 10/11 for [−10, −1]
    assert runs["case1"]["share"]["s2"] == pytest.approx(10 / 11, abs=0.01)
    assert runs["case1_J0_-5_-5"]["share"]["s2"] == pytest.approx(0.5, abs=0.01)
    # CASE 3 shares the task and W1 works both sides of its range
    c3 = runs["case3"]
    assert 0.2 < c3["share"]["s2"] < 0.8
    w1 = c3["ranges"]["w1"]
    assert w1["min_reached_deg"] < 47.2 and w1["max_reached_deg"] > 52.8
    # Ĵ learns W1's entry where W1 moves (CASE 2): it ends near the true one
    jm = runs["case2"]["jacobian"]
    assert jm["jhat_final"][1] == pytest.approx(jm["jtrue_final"][1], rel=0.1)


def test_files_exist_with_the_right_columns(quick_out: tuple[Path, int, str]) -> None:
    out = quick_out[0]
    specs = {s.key: s for s in plan("projection", quick=True)}
    assert set(specs) == RUN_KEYS
    for key, spec in specs.items():
        with (out / f"{key}.csv").open() as f:
            reader = csv.reader(f)
            header = next(reader)
            n_rows = sum(1 for _ in reader)
        assert header == sample_columns(spec.config)
        assert n_rows == spec.config.n_cycles
        side = json.loads((out / f"{key}.json").read_text())
        assert side["columns"] == header and side["n_samples"] == n_rows
        assert side["csv"] == f"{key}.csv" and side["status"] == "finished"
        assert side["units"]["theta_6_deg"] == "deg"
        assert side["software"] == software_versions()
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    md = (out / "report.md").read_text()
    versions = _report(out)["software"]
    assert versions == software_versions() and "mujoco" in versions and "opencv" in versions
    assert f"numpy {versions['numpy']}" in md and f"mujoco {versions['mujoco']}" in md
    assert "| claim |" in md and "PASS" in md and "What differs from the paper" in md
    for name in FIGURES:
        assert f"]({name})" in md
    for path in out.iterdir():  # no absolute path of this machine in any written file
        if path.suffix in (".md", ".json"):
            assert str(out) not in path.read_text(), path.name


# A run's step reaches the method's parts through its checked-input methods, and a
# one-row step (CASE 2 and 3) through their float forms: break both.


def _broken_estimator(self: core.JacobianEstimator, dx: object, u: object) -> np.ndarray:
    return np.array(self.J)  # never learns: Ĵ stays Ĵ(0)


def _broken_estimator_row(self: core.JacobianEstimator, dx: float, u: object) -> list[float]:
    return list(self._J[0].tolist())  # the one-row form: never learns either


def _no_torque(self: core.TorquePotential, integral: list[float]) -> list[float]:
    return [1.0] * self.n  # Φ3 without torque information


def _no_range(self: core.JointRangePotential, theta: object, u: object) -> list[float]:
    return [self.eps2] * self.n  # Φ2 never rises near a limit


@pytest.mark.slow
@pytest.mark.parametrize(
    ("patches", "must_fail"),
    [
        (
            [
                (core.JacobianEstimator, "_update", _broken_estimator),
                (core.JacobianEstimator, "_update_one_row", _broken_estimator_row),
            ],
            {"jacobian_explains"},
        ),
        ([(core.TorquePotential, "_weights_list", _no_torque)], {"case2_w1", "case2_spread"}),
        (
            [(core.JointRangePotential, "_weights_list", _no_range)],
            {"case3_range", "case3_limit", "A2"},
        ),
    ],
    ids=["estimator", "torque", "range"],
)
def test_claims_fail_when_the_method_is_broken(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    patches: list[tuple[type, str, object]],
    must_fail: set[str],
) -> None:
    for target, name, fake in patches:
        monkeypatch.setattr(target, name, fake)
    result = reproduce(tmp_path, feature_source="projection", quick=True, quiet=True)
    failed = {c.id for c in result.claims if not c.passed}
    assert must_fail <= failed, failed
    assert not result.all_passed


def test_the_metrics_take_motion_and_ranges_from_the_summary() -> None:
    """One answer for "nothing moved" (None: undefined share), from the summary down."""
    cfg = plan("projection", quick=True)[2].config  # case3: S2, W1, W1 ranged
    cols = sample_columns(cfg)
    rows = np.zeros((6, len(cols)))
    rows[:, cols.index("t_s")] = np.arange(6) * cfg.control_period_s
    rows[:, cols.index("theta_6_deg")] = [50.0, 50.0, 53.5, 53.5, 50.0, 50.0]
    table = SampleTable(cols, rows)
    still = summarize(cfg, cols, rows)
    m = run_metrics(cfg, still, table)
    assert m["share"] == still.motion_share == {"s2": None, "w1": None}
    w1 = m["ranges"]["w1"]
    assert (w1["max_excursion_deg"], w1["max_reached_deg"]) == (0.5, 53.5)
    assert w1["span_deg"] == 3.5
    assert all(set(r["share"].values()) == {None} for r in w1["regimes"].values())
    rows[:, cols.index("u_2_deg")] = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    rows[:, cols.index("u_6_deg")] = [3.0, 3.0, 0.0, 0.0, 0.0, 0.0]
    moved = summarize(cfg, cols, rows)
    m = run_metrics(cfg, moved, SampleTable(cols, rows))
    assert m["share"] == moved.motion_share == {"s2": 0.25, "w1": 0.75}
    assert m["motion_deg"] == moved.total_motion_deg and m["final_error_px"] == 0.0


def test_the_methods_section_in_quick_mode(quick_out: tuple[Path, int, str]) -> None:
    from server.reproduce.methods import FIGURE, METHOD_J0S, methods_plan

    out = quick_out[0]
    report = _report(out)
    section = report["methods"]
    runs = section["runs"]
    specs = methods_plan("projection", quick=True)
    assert set(runs) == {s.key for s in specs}
    assert len(runs) == len(core.method_names()) * len(METHOD_J0S) + 2
    for spec in specs:
        m = runs[spec.key]
        assert m["method"] == spec.config.method and m["status"] == "finished"
        side = json.loads((out / f"{spec.key}.json").read_text())
        assert side["config"]["method"] == spec.config.method  # the files say which ran
        assert side["summary"]["method"] == spec.config.method
        assert side["method"] == spec.config.method and side["section"] == spec.section
    oracle = [m for m in runs.values() if m["oracle"]]
    assert oracle and all(m["method"] == "calibrated_ibvs" for m in oracle)
    ids = {c["id"] for c in report["claims"]}
    assert {"M1", "M2", "M3", "M4", "M5", "M6"} <= ids
    assert (out / FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert "## Methods side by side" in md and f"]({FIGURE})" in md
    assert "`calibrated_ibvs` (oracle)" in md and "feed-forward" in md
    sine = {m["feedforward"]: m["rms_error_px"] for m in runs.values() if m["section"] == "sine"}
    assert sine[True] < 0.5 * sine[False]


def test_runs_in_worker_processes_write_the_files_of_runs_in_this_thread(
    tmp_path: Path,
) -> None:
    from server.reproduce.experiment import run_all

    specs = plan("projection", quick=True)[:2]
    here = run_all(specs, tmp_path / "here", workers=1)
    there = run_all(specs, tmp_path / "there", workers=2)
    for a, b in zip(here, there, strict=True):
        assert a.result.status == b.result.status == "finished"
        assert (tmp_path / "here" / a.csv_name).read_bytes() == (
            tmp_path / "there" / b.csv_name
        ).read_bytes()


def test_the_seven_joint_section_in_quick_mode(quick_out: tuple[Path, int, str]) -> None:
    from server.reproduce.arm7 import CONTROL_KEY, FIGURES, PRESET_NAMES, arm7_plan

    out = quick_out[0]
    report = _report(out)
    section = report["arm7"]
    runs = section["runs"]
    assert list(runs) == [s.key for s in arm7_plan("projection")]
    assert list(runs) == [*PRESET_NAMES, CONTROL_KEY]
    claims = {c["id"]: c for c in report["claims"]}
    assert {claims[i]["verdict"] for i in ("A1", "A2", "A3")} == {"PASS"}
    for key, m in runs.items():
        assert m["status"] == "finished"
        assert set(m["final_abs_error_px"]) == set(m["features"])
        assert max(m["final_abs_error_px"].values()) <= 1.0  # A1, from the run's own numbers
        assert len(m["joints"]) == 7 and set(m["motion_share"]) == set(m["joints"])
        assert m["cycles_per_wall_s"] > 0 and m["explore_cycles"] >= 14
        side = json.loads((out / f"{key}.json").read_text())
        assert side["summary"]["final_abs_error_px"] == m["final_abs_error_px"]
        if not m["control"]:  # A2: no joint left its range with Φ2
            assert m["worst_excursion_deg"] == 0.0 and not any(m["samples_outside"].values())
    assert runs[CONTROL_KEY]["worst_excursion_deg"] >= 1.0  # A3
    assert runs[CONTROL_KEY]["alpha"] == [0.0, 0.0, 1.0]
    assert claims["A3"]["value"] == runs[CONTROL_KEY]["worst_excursion_deg"]
    assert len(runs["arm7_pose"]["features"]) == 6
    md = (out / "report.md").read_text()
    assert "## Seven joints" in md
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({name})" in md
