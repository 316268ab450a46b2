"""The reproduction's seven-joint section: its claims follow the runs' numbers."""

from __future__ import annotations

from typing import Any

import pytest

from server.reproduce.arm7 import CONTROL_KEY, PRESET_NAMES, arm7_claims, arm7_tables
from server.sim.config import JOINT_NAMES, PRESETS


def _runs(*, error: float = 0.2, excursion: float = 0.0, control: float = 4.0) -> dict:
    runs: dict[str, Any] = {}
    for key in (*PRESET_NAMES, CONTROL_KEY):
        name = "arm7_limits" if key == CONTROL_KEY else key
        features = list(PRESETS[name][1].features)
        x = control if key == CONTROL_KEY else (excursion if key == "arm7_limits" else 0.0)
        exc = {j: 0.0 for j in JOINT_NAMES} | {"w2": x}
        runs[key] = {
            "key": key,
            "control": key == CONTROL_KEY,
            "status": "finished",
            "features": features,
            "joints": list(JOINT_NAMES),
            "final_abs_error_px": {f: error for f in features},
            "final_error_px": error,
            "motion_share": {j: 1 / 7 for j in JOINT_NAMES},
            "max_excursion_deg": exc,
            "samples_outside": {j: int(v > 0) * 10 for j, v in exc.items()},
            "worst_joint": "w2",
            "worst_excursion_deg": x,
            "rms_track_err_px": 0.1,
            "cycles_per_wall_s": 100.0,
            "realtime_factor": 3.4,
        }
    return runs


def _verdicts(runs: dict) -> dict[str, bool]:
    return {c.id: c.passed for c in arm7_claims(runs)}


def test_the_claims_pass_on_the_expected_numbers() -> None:
    claims = arm7_claims(_runs())
    assert [c.id for c in claims] == ["A1", "A2", "A3"]
    assert all(c.passed for c in claims), [c.measured for c in claims]
    assert claims[0].value == pytest.approx(0.2)
    assert claims[1].value == 0.0 and claims[2].value == 4.0


@pytest.mark.parametrize(
    ("change", "fails"),
    [
        ({"error": 1.5}, "A1"),
        ({"excursion": 0.01}, "A2"),
        ({"control": 0.5}, "A3"),
        ({"control": 0.0}, "A3"),
    ],
)
def test_each_claim_fails_when_its_number_does(change: dict, fails: str) -> None:
    verdicts = _verdicts(_runs(**change))
    assert not verdicts[fails]
    assert all(v for k, v in verdicts.items() if k != fails), verdicts


def test_a_run_that_failed_or_lacks_a_feature_fails_a1() -> None:
    runs = _runs()
    runs["arm7_pose"]["status"] = "failed"
    assert not _verdicts(runs)["A1"]
    runs = _runs()
    del runs["arm7_pose"]["final_abs_error_px"]["c2.v"]
    assert not _verdicts(runs)["A1"]


def test_a_sample_outside_fails_a2_even_at_zero_excursion() -> None:
    runs = _runs()
    runs["arm7_point"]["samples_outside"]["s1"] = 1
    assert not _verdicts(runs)["A2"]


def test_the_tables_list_every_run_feature_and_joint() -> None:
    text = "\n".join(arm7_tables(_runs()))
    for key in (*PRESET_NAMES, CONTROL_KEY):
        assert f"`{key}`" in text
    assert "c2.v 0.200" in text and "| 6 × 7 |" in text
    assert "| run | S1 | S2 | S3 | E1 | E2 | W1 | W2 |" in text
