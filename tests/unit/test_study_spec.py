"""Study specs: expansion (grid, dotted paths, runs, random, repeats) and every refusal."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from server.sim.config import PRESETS
from server.studies.spec import (
    MAX_STUDY_RUNS,
    StudyInvalid,
    StudyLimits,
    StudySpec,
    apply_path,
    expand,
    path_unit,
)

BASE = {"preset": "case3", "overrides": {"feature_source": "projection", "duration_s": 1.0}}


def spec(**kw: Any) -> StudySpec:
    return StudySpec.model_validate({"name": "t", "base": BASE, **kw})


def get_path(config: Any, path: str) -> Any:
    node = config.model_dump(mode="json")
    for part in path.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


# --- hypothesis: expansion against generated specs ----------------------------------------
FIELDS = {
    "gain": st.floats(0.01, 2.0),
    "rho": st.floats(0.01, 10.0),
    "noise_px": st.floats(0.0, 5.0),
    "alpha.1": st.floats(0.0, 1e-3),
    "J0.0.1": st.floats(-5.0, -0.5),
    "joint_ranges_deg.w1": st.tuples(st.floats(40.0, 49.0), st.floats(51.0, 60.0)).map(list),
}


@st.composite
def specs(draw: st.DrawFn) -> dict[str, Any]:
    names = draw(st.lists(st.sampled_from(sorted(FIELDS)), min_size=1, max_size=4, unique=True))
    split = draw(st.integers(0, len(names)))
    grid_fields, other = names[:split], names[split:]
    grid = {
        f: draw(st.lists(FIELDS[f], min_size=1, max_size=3, unique_by=repr)) for f in grid_fields
    }
    out: dict[str, Any] = {"grid": grid, "repeats": draw(st.integers(1, 3))}
    if other and draw(st.booleans()):
        runs_field = other[0]
        out["runs"] = [{runs_field: v} for v in draw(st.lists(FIELDS[runs_field], max_size=3))]
        other = other[1:]
    if other and draw(st.booleans()):
        fields = {}
        for f in other:
            if f == "joint_ranges_deg.w1":
                fields[f] = {"choices": [[45.0, 55.0], [46.0, 54.0]]}
            elif f == "J0.0.1":
                fields[f] = [-5.0, -0.5]
            else:
                fields[f] = {"low": 0.01, "high": 0.5}
        out["random"] = {"fields": fields, "count": draw(st.integers(1, 3)), "seed": 7}
    return out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs())
def test_expansion_matches_the_spec(raw: dict[str, Any]) -> None:
    s = spec(**raw)
    points = expand(s)
    n_runs = max(1, len(s.runs))
    n_grid = math.prod(len(v) for v in s.grid.values())
    n_random = s.random.count if s.random is not None else 1
    assert len(points) == s.count() == n_runs * n_grid * n_random * s.repeats
    assert [p.index for p in points] == list(range(len(points)))
    # every grid combination appears once per (run entry, random sample, repeat)
    combos = [tuple(repr(p.params[f]) for f in s.grid) for p in points]
    for combo in itertools.product(*([repr(v) for v in vs] for vs in s.grid.values())):
        assert combos.count(combo) == n_runs * n_random * s.repeats
    base_seed = PRESETS["case3"][1].seed
    for p in points:
        assert set(p.params) == set(s.swept())
        for path, value in p.params.items():  # the value really is in the config
            got = get_path(p.config, path)
            assert got == pytest.approx(value), path
        assert p.config.seed == base_seed + p.repeat
        assert p.config.duration_s == 1.0  # the base's overrides hold everywhere
    by_point: dict[int, list[int]] = {}
    for p in points:
        by_point.setdefault(p.point, []).append(p.config.seed)
    for seeds in by_point.values():  # repeats have distinct seeds
        assert len(set(seeds)) == len(seeds) == s.repeats


def test_the_documented_example_has_nine_runs() -> None:
    (example,) = StudySpec.model_json_schema()["examples"]  # the one the API docs show
    s = StudySpec.model_validate(example)
    points = expand(s)
    assert len(points) == 9
    assert points[1].config.alpha == (0.0, 2e-6, 1.0)
    assert points[1].config.gain == 0.05
    assert points[8].params == {"alpha": [0, 2e-4, 1], "gain": 0.1}


def test_runs_multiply_with_the_grid_in_order() -> None:
    s = spec(runs=[{"alpha": [1, 0, 0]}, {"alpha": [0, 0, 1]}], grid={"gain": [0.05, 0.1]})
    points = expand(s)
    assert [(p.params["alpha"], p.params["gain"]) for p in points] == [
        ([1, 0, 0], 0.05),
        ([1, 0, 0], 0.1),
        ([0, 0, 1], 0.05),
        ([0, 0, 1], 0.1),
    ]


def test_dotted_paths_reach_nested_fields() -> None:
    sine = {"kind": "sine", "amplitude_px": [20.0], "period_s": 4.0}
    s = StudySpec.model_validate(
        {
            "name": "t",
            "base": {"preset": "case1", "overrides": {"target": {"schedule": sine}}},
            "grid": {
                "target.schedule.amplitude_px": [[10.0], [30.0]],
                "camera_faults.drop_probability": [0.0, 0.1],
                "J0.0.0": [-8.0],
            },
        }
    )
    points = expand(s)
    assert [p.config.target.schedule.amplitude_px for p in points[::2]] == [[10.0], [30.0]]  # type: ignore[union-attr]
    assert points[1].config.camera_faults.drop_probability == 0.1
    assert all(p.config.J0 == [[-8.0, -1.0]] for p in points)


def test_apply_path_copies_only_what_it_changes() -> None:
    base = {"a": {"b": [1, 2]}, "c": {"d": 1}}
    data = dict(base)
    apply_path(data, "a.b.1", 5)
    assert data["a"]["b"] == [1, 5] and base["a"]["b"] == [1, 2]
    assert data["c"] is base["c"]


def test_random_draws_repeat_with_the_seed_and_stay_in_range() -> None:
    fields = {
        "gain": [0.02, 0.2],
        "alpha.1": {"low": 1e-6, "high": 1e-3, "scale": "log"},
        "latency_frames": {"low": 0, "high": 3, "integer": True},
        "feature_source": {"choices": ["projection", "vision"]},
    }
    one = expand(spec(random={"fields": fields, "count": 20, "seed": 3}))
    two = expand(spec(random={"fields": fields, "count": 20, "seed": 3}))
    other = expand(spec(random={"fields": fields, "count": 20, "seed": 4}))
    assert [p.params for p in one] == [p.params for p in two]
    assert [p.params for p in one] != [p.params for p in other]
    for p in one:
        assert 0.02 <= p.config.gain <= 0.2
        assert 1e-6 <= p.config.alpha[1] <= 1e-3
        assert p.config.latency_frames in (0, 1, 2, 3)
        assert p.config.feature_source in ("projection", "vision")
    assert len({p.config.feature_source for p in one}) == 2


def test_units_of_paths() -> None:
    assert path_unit("gain") == "-"
    assert path_unit("alpha.1") == "deg²"
    assert path_unit("rho") == "deg²"
    assert path_unit("J0") == "px/deg"
    assert path_unit("noise_px") == "px"
    assert path_unit("joint_ranges_deg.w1") == "deg"
    assert path_unit("target.schedule.amplitude_px") == "px"


# --- refusals -----------------------------------------------------------------------------
def refusal(s: StudySpec, limits: StudyLimits | None = None) -> list[dict[str, Any]]:
    with pytest.raises(StudyInvalid) as info:
        expand(s, limits)
    return info.value.issues


def test_an_invalid_value_names_the_field_and_the_point() -> None:
    issues = refusal(spec(grid={"gain": [0.05, 5.0], "rho": [0.5]}))
    assert len(issues) == 1
    assert issues[0]["loc"] == ["grid", "gain"]
    assert "gain=5.0" in issues[0]["msg"] and "rho=0.5" in issues[0]["msg"]
    assert "less than or equal to 2" in issues[0]["msg"]


def test_an_invalid_combination_is_refused_with_its_values() -> None:
    issues = refusal(spec(grid={"J0": [[[-10.0, -1.0]], [[1.0, 2.0, 3.0]]]}))
    assert issues[0]["loc"] == ["grid", "J0"]
    assert "J0=[[1.0, 2.0, 3.0]]" in issues[0]["msg"] and "column" in issues[0]["msg"]


def test_a_bad_base_override_is_named_in_the_base() -> None:
    s = StudySpec.model_validate(
        {
            "name": "t",
            "base": {"preset": "case3", "overrides": {"rho": -1}},
            "grid": {"gain": [0.1]},
        }
    )
    assert refusal(s)[0]["loc"] == ["base", "overrides", "rho"]


def test_a_list_position_that_does_not_exist() -> None:
    issues = refusal(spec(grid={"alpha.5": [1.0]}))
    assert issues[0]["loc"] == ["grid", "alpha.5"]
    assert "0 … 2" in issues[0]["msg"]


def test_more_than_the_run_limit_is_refused_before_expanding() -> None:
    big = spec(grid={"gain": [0.05] * 200, "rho": [0.5] * 100})  # 20,000 runs
    issues = refusal(big)
    assert issues[0]["loc"] == [] and issues[0]["type"] == "limit_exceeded"
    assert "20,000" in issues[0]["msg"] and f"{MAX_STUDY_RUNS:,}" in issues[0]["msg"]
    assert (
        "limit of 4" in refusal(spec(grid={"gain": [0.05] * 5}), StudyLimits(max_runs=4))[0]["msg"]
    )


def test_server_sample_limits_are_refused() -> None:
    per_run = refusal(spec(grid={"duration_s": [1.0, 30.0]}), StudyLimits(max_samples=100))
    assert per_run[0]["loc"] == ["grid", "duration_s"] and "30.0" in per_run[0]["msg"]
    longest = refusal(spec(grid={"duration_s": [1.0, 30.0]}), StudyLimits(max_duration_s=10))
    assert "longer than this server's limit" in longest[0]["msg"]
    total = refusal(spec(grid={"gain": [0.05, 0.1]}, repeats=3), StudyLimits(max_study_samples=100))
    assert total[0]["loc"] == [] and "samples per study" in total[0]["msg"]


def test_realtime_runs_are_refused() -> None:
    issues = refusal(spec(grid={"pace": ["fast", "realtime"]}))
    assert issues[0]["loc"] == ["grid", "pace"] and "fast" in issues[0]["msg"]


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        ({"grid": {"nonsense": [1]}}, "unknown field 'nonsense'"),
        ({"grid": {"gain": []}}, "at least one value"),
        ({"grid": {"gain..x": [1]}}, "not a field path"),
        ({"grid": {"alpha": [[0, 0, 1]]}, "runs": [{"alpha.1": 1}]}, "swept by grid too"),
        ({"runs": [{"gain": 0.1}], "random": {"fields": {"gain": [0, 1]}, "count": 1}}, "gain"),
        ({"random": {"fields": {"gain": [0.5, 0.1]}, "count": 2}}, "must be ≥ low"),
        ({"random": {"fields": {"gain": {"low": 0, "high": 1, "scale": "log"}}, "count": 1}}, ">"),
        ({"repeats": 0}, "greater than or equal to 1"),
        ({"bogus": 1}, "Extra inputs"),
    ],
)
def test_malformed_specs_are_refused_by_the_schema(raw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ValidationError) as info:
        spec(**raw)
    assert needle in str(info.value)


def test_an_unknown_preset_and_a_saved_one() -> None:
    s = StudySpec.model_validate({"name": "t", "base": {"preset": "mine"}, "grid": {"gain": [0.1]}})
    issues = refusal(s)
    assert issues[0]["loc"] == ["base", "preset"] and "unknown preset 'mine'" in issues[0]["msg"]
    saved = PRESETS["case1"][1].model_dump(mode="json") | {"rho": 2.0}
    points = expand(s, saved=lambda name: saved if name == "mine" else None)
    assert points[0].config.rho == 2.0 and points[0].config.gain == 0.1
