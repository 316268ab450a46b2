"""The run configuration schema and the paper presets."""

import pytest
from pydantic import ValidationError

from server.sim.config import PRESETS, RunConfig, Target, parse_set_option, preset


def error_fields(exc: ValidationError) -> set[str]:
    return {".".join(str(p) for p in e["loc"]) for e in exc.errors()}


def test_presets_carry_the_papers_numbers() -> None:
    for name, alpha in [("case1", (1, 0, 0)), ("case2", (0, 0, 1)), ("case3", (0, 2e-5, 1))]:
        cfg = PRESETS[name][1]
        assert cfg.alpha == alpha
        assert cfg.J0 == [[-10.0, -1.0]]
        assert cfg.rho == 0.5 and cfg.gain == 0.05
        assert cfg.joint_ranges_deg == {"w1": (47.0, 53.0)}
        assert cfg.active_joints == [2, 6] and cfg.features == ["v"]
        assert cfg.control_period_s == 0.034
        assert cfg.estimator == "broyden" and cfg.W_diag is None


def test_every_field_documents_its_unit_or_meaning() -> None:
    schema = RunConfig.model_json_schema()
    for name, prop in schema["properties"].items():
        assert prop.get("description"), f"{name} has no description"


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"gain": float("nan")}, "gain"),
        ({"gain": -0.05}, "gain"),
        ({"rho": 0.0}, "rho"),
        ({"alpha": [1.0, -1.0, 0.0]}, "alpha.1"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"active_joints": [2, 9]}, "active_joints"),
        ({"joint_ranges_deg": {"w1": [53.0, 47.0]}}, "joint_ranges_deg"),
        ({"joint_ranges_deg": {"elbow": [0.0, 1.0]}}, "joint_ranges_deg"),
        ({"J0": [[-10.0, -1.0, 3.0]]}, ""),
        ({"control_period_s": 0.0345}, ""),
        ({"pace": "slow"}, "pace"),
        ({"no_such_field": 1}, "no_such_field"),
        ({"J0": [[0.0, 0.0]]}, ""),
        ({"phi2_cap": 1e-4}, ""),
        ({"W_diag": [0.0, 0.0]}, ""),
        ({"image_width_px": 1280}, "image_width_px"),
        (
            {
                "target": {
                    "schedule": {
                        "kind": "sine",
                        "amplitude_px": [5.0],
                        "offset_px": [1.0, 2.0],
                        "period_s": 1.0,
                    }
                }
            },
            "",
        ),
    ],
)
def test_bad_values_are_rejected_naming_the_field(overrides: dict, field: str) -> None:
    with pytest.raises(ValidationError) as info:
        preset("case3", overrides)
    text = str(info.value)
    if field:
        assert field in error_fields(info.value), text
    key = next(iter(overrides))
    assert key in text


def test_unknown_preset_lists_the_known_ones() -> None:
    with pytest.raises(KeyError, match="case1, case2, case3"):
        preset("case4")


def test_range_for_a_joint_that_is_not_active_is_rejected() -> None:
    with pytest.raises(ValidationError, match="'s1' is not an active joint"):
        preset("case3", {"joint_ranges_deg": {"s1": [-10.0, 10.0]}})


def test_target_schedules() -> None:
    t = Target.model_validate(
        {"schedule": {"kind": "steps", "steps": [{"t_s": 1, "offset_px": [-60]}]}}
    )
    assert t.value_px(0.5, [120.0]) == [120.0]
    assert t.value_px(1.0, [120.0]) == [60.0]
    s = Target.model_validate(
        {"reference": "absolute", "schedule": {"kind": "sine", "amplitude_px": [10], "period_s": 4}}
    )
    assert s.value_px(1.0, [120.0])[0] == pytest.approx(10.0)
    with pytest.raises(ValidationError, match="non-decreasing"):
        Target.model_validate(
            {
                "schedule": {
                    "kind": "steps",
                    "steps": [{"t_s": 2, "offset_px": [1]}, {"t_s": 1, "offset_px": [2]}],
                }
            }
        )


def test_parse_set_option() -> None:
    assert parse_set_option("gain=0.1") == ("gain", 0.1)
    assert parse_set_option('pace="fast"') == ("pace", "fast")
    assert parse_set_option("pace=fast") == ("pace", "fast")
    assert parse_set_option("alpha=[0,0,1]") == ("alpha", [0, 0, 1])
    with pytest.raises(ValueError, match="key=value"):
        parse_set_option("gain")


def test_method_names_are_the_cores() -> None:
    from typing import get_args

    from core import method_names
    from server.sim.config import MethodName

    assert get_args(MethodName) == method_names()
    cfg = RunConfig()
    assert cfg.method == "adaptive_wpinv" and cfg.feedforward is False
    assert all(p[1].method == "adaptive_wpinv" for p in PRESETS.values())


def test_method_and_its_parameters_are_validated_naming_the_field() -> None:
    cfg = RunConfig(method="adaptive_gradient_projection", k_H_deg2=2.5, feedforward=True)
    assert cfg.k_H_deg2 == 2.5 and cfg.feedforward
    with pytest.raises(ValidationError) as exc:
        RunConfig(method="ibvs")  # type: ignore[arg-type]
    assert "method" in error_fields(exc.value)
    with pytest.raises(ValidationError) as exc:
        RunConfig(k_H_deg2=-1.0)
    assert "k_H_deg2" in error_fields(exc.value)
    with pytest.raises(ValidationError) as exc:
        RunConfig(method="adaptive_wln", wln_cap=1.0)
    assert "wln_cap" in error_fields(exc.value)
    with pytest.raises(ValidationError, match="strict_limits: only the adaptive_wpinv"):
        RunConfig(method="adaptive_pinv", strict_limits=True)
    assert preset("case3", {"method": "adaptive_wln"}).method == "adaptive_wln"


def test_each_methods_settings_are_run_config_fields() -> None:
    from core import method_class, method_names

    for name in method_names():
        assert set(method_class(name).settings) <= set(RunConfig.model_fields), name
