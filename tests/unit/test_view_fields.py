"""GUI values ↔ run config: the log-scale α slider, the target schedule, the next run's config."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from server.sim.config import PAPER_SCHEDULE, PRESETS, RunConfig, preset
from server.view.fields import (
    ALPHA_LOG_MAX,
    ALPHA_LOG_MIN,
    ALPHA_LOG_OFF,
    ALPHA_MAX,
    ALPHA_SLIDER_MAX,
    GAIN_MAX,
    FieldError,
    alpha_to_slider,
    changed_fields,
    config_from_fields,
    describe_error,
    fields_from_config,
    format_number,
    gui_from_target,
    parse_alpha,
    parse_gain,
    preset_fields,
    round_sig,
    slider_to_alpha,
    target_from_gui,
)


def test_slider_ends_are_1e_minus_6_and_10_and_the_far_left_is_zero() -> None:
    assert slider_to_alpha(ALPHA_LOG_MIN) == 1e-6
    assert slider_to_alpha(ALPHA_LOG_MAX) == 10.0
    assert slider_to_alpha(ALPHA_LOG_OFF) == 0.0
    assert slider_to_alpha(0.0) == 1.0
    assert alpha_to_slider(0.0) == ALPHA_LOG_OFF
    assert alpha_to_slider(1e-6) == pytest.approx(-6.0)
    assert alpha_to_slider(10.0) == pytest.approx(1.0)
    assert alpha_to_slider(1e3) == pytest.approx(1.0)  # clipped to the slider
    assert alpha_to_slider(1e-9) == pytest.approx(-6.0)


def test_the_case3_weight_survives_the_slider() -> None:
    assert alpha_to_slider(2e-5) == pytest.approx(-4.7)
    assert slider_to_alpha(alpha_to_slider(2e-5)) == pytest.approx(2e-5, rel=0.01)


@given(st.floats(min_value=ALPHA_LOG_MIN, max_value=ALPHA_LOG_MAX))
def test_slider_round_trip_is_within_one_step(position: float) -> None:
    alpha = slider_to_alpha(position)
    assert 1e-6 <= alpha <= 10.0
    # half a slider step, plus the 3-digit rounding of α (≤ log10(1.005) decades)
    assert abs(alpha_to_slider(alpha) - position) <= 0.05 / 2 + 2.2e-3


@given(st.floats(min_value=1e-6, max_value=10.0))
def test_slider_position_is_log10_of_alpha(alpha: float) -> None:
    assert abs(alpha_to_slider(alpha) - math.log10(alpha)) <= 0.025 + 1e-9


def test_round_sig() -> None:
    assert round_sig(1.99526e-5) == 2.0e-5
    assert round_sig(0.0) == 0.0
    assert round_sig(123456.0, 2) == 120000.0


def test_paper_steps_at_the_papers_peak_are_the_papers_schedule() -> None:
    schedule, peak, _ = gui_from_target(PAPER_SCHEDULE)
    assert schedule == "paper steps" and peak > 0
    assert target_from_gui("paper steps", peak, 10.0, 1) == PAPER_SCHEDULE
    half = target_from_gui("paper steps", peak / 2, 10.0, 1)
    for t in (0.0, 1.5, 5.0, 12.0, 29.0):
        assert half.value_px(t, [0.0])[0] == 0.5 * PAPER_SCHEDULE.value_px(t, [0.0])[0]


@pytest.mark.parametrize("schedule", ["constant", "paper steps", "sine"])
def test_target_round_trip(schedule: str) -> None:
    target = target_from_gui(schedule, -25.0, 8.0, 1)
    back = gui_from_target(target)
    assert back[0] == schedule
    assert back[1] == -25.0
    assert target.width() == 1
    x0 = [100.0]
    if schedule == "constant":
        assert target.value_px(5.0, x0) == [75.0]
    if schedule == "sine":
        assert target.value_px(2.0, x0) == pytest.approx([100.0 - 25.0])


def test_target_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="schedule: unknown 'ramp'"):
        target_from_gui("ramp", 1.0, 1.0, 1)
    with pytest.raises(ValueError, match="sine period"):
        target_from_gui("sine", 1.0, 0.0, 1)


@pytest.mark.parametrize("name", list(PRESETS))
def test_start_submits_the_preset_in_real_time(name: str) -> None:
    config = config_from_fields(fields_from_config(name, PRESETS[name][1]))
    assert isinstance(config, RunConfig)
    expected = preset(name, {"pace": "realtime"})
    assert config == expected


def test_gui_values_override_the_preset() -> None:
    values = fields_from_config("case1", PRESETS["case1"][1]).with_(
        alpha=(0.0, 2e-5, 1.0),
        gain=0.1,
        J0=((-8.0, -2.0),),
        rho=0.25,
        duration_s=12.0,
        schedule="constant",
        target_px=-30.0,
    )
    config = config_from_fields(values)
    assert config.alpha == (0.0, 2e-5, 1.0)
    assert (config.gain, config.rho, config.duration_s) == (0.1, 0.25, 12.0)
    assert config.J0 == [[-8.0, -2.0]]
    assert config.target.value_px(3.0, [10.0]) == [-20.0]


def test_invalid_values_are_reported_by_field() -> None:
    values = fields_from_config("case1", PRESETS["case1"][1]).with_(gain=0.0)
    with pytest.raises(ValidationError) as info:
        config_from_fields(values)
    assert describe_error(info.value).startswith("gain:")
    assert describe_error(KeyError("unknown preset 'x'")) == "unknown preset 'x'"
    assert describe_error(ValueError("gain: bad")) == "gain: bad"


def test_start_keeps_the_shape_of_a_run_shown_from_elsewhere() -> None:
    shown = preset(
        "case2",
        {"active_joints": [2, 4, 6], "J0": [[-10.0, -3.0, -1.0]], "joint_ranges_deg": {}},
    )
    values = fields_from_config("case2", shown)
    assert values.joints == (2, 4, 6) and values.features == ("v",)
    config = config_from_fields(values.with_(J0=((-9.0, -3.0, -1.0),)))
    assert config.active_joints == [2, 4, 6] and config.J0 == [[-9.0, -3.0, -1.0]]


# --- typed values: parsed with float(), validated, never mangled -------------------------
@pytest.mark.parametrize(
    ("text", "i", "value"),
    [("2e-5", 1, 2e-5), ("1E-6", 0, 1e-6), (" 0.5 ", 2, 0.5), ("0", 0, 0.0), ("10", 2, 10.0)],
)
def test_alpha_boxes_read_scientific_notation(text: str, i: int, value: float) -> None:
    assert parse_alpha(text, i) == value


@pytest.mark.parametrize(
    ("text", "i", "why"),
    [
        ("-1e9", 2, "α3 [-]: -1e9 is out of range (allowed α3 ≥ 0)"),
        ("-1", 0, "α1 [-]: -1 is out of range (allowed α1 ≥ 0)"),
        ("-0.5", 1, "α2 [deg²]: -0.5 is out of range"),
        ("nan", 1, "α2 [deg²]: 'nan' is not a finite number (allowed α2 ≥ 0)"),
        ("inf", 0, "not a finite number"),
        ("abc", 2, "α3 [-]: 'abc' is not a number (allowed α3 ≥ 0"),
        ("1,5", 2, "'1,5' is not a number"),
        ("", 0, "α1 [-] is empty"),
    ],
)
def test_bad_alpha_text_is_refused_naming_the_field_and_range(text: str, i: int, why: str) -> None:
    with pytest.raises(FieldError, match=re.escape(why)) as info:
        parse_alpha(text, i)
    assert info.value.field == f"α{i + 1}"


def test_the_gain_box_allows_0_lt_k_le_2() -> None:
    assert parse_gain("5e-3") == 0.005
    assert parse_gain("2") == GAIN_MAX == 2.0
    for bad in ("0", "-0.1", "2.01", "1e9", "x"):
        with pytest.raises(FieldError, match=r"K \[-\].*0 < K ≤ 2"):
            parse_gain(bad)


@pytest.mark.parametrize(
    ("value", "text"),
    [(0.0, "0"), (-0.0, "0"), (2e-5, "2e-5"), (0.05, "0.05"), (1.0, "1"), (10.0, "10")],
)
def test_numbers_are_shown_as_typed(value: float, text: str) -> None:
    assert format_number(value) == text


@given(st.floats(min_value=0.0, max_value=1e300))
def test_a_shown_alpha_reads_back_exactly(alpha: float) -> None:
    assert parse_alpha(format_number(alpha), 0) == alpha


# --- the log slider: every allowed α has a position that reads back ----------------------
def test_every_allowed_alpha_is_on_the_slider_and_zero_is_its_far_left() -> None:
    assert alpha_to_slider(0.0) == ALPHA_LOG_OFF == -7.0  # the box beside it shows −7
    assert slider_to_alpha(ALPHA_LOG_OFF) == 0.0
    assert alpha_to_slider(ALPHA_SLIDER_MAX) == ALPHA_LOG_MAX  # the right end: no clipping
    for alpha in (1e-6, 1e-4, 0.01, 1.0, 10.0):
        assert slider_to_alpha(alpha_to_slider(alpha)) == alpha  # every mark reads back


@given(st.floats(min_value=0.0, max_value=1e300))
def test_slider_positions_of_allowed_alphas_are_within_the_slider(alpha: float) -> None:
    assert ALPHA_LOG_OFF <= alpha_to_slider(alpha) <= ALPHA_LOG_MAX


# --- presets ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(PRESETS))
def test_a_preset_loads_its_own_values_and_is_unchanged(name: str) -> None:
    values = preset_fields(name)
    assert values == fields_from_config(name, PRESETS[name][1])
    assert values.alpha == PRESETS[name][1].alpha
    assert changed_fields(values, values) == []
    assert config_from_fields(values) == preset(name, {"pace": "realtime"})


def test_changed_fields_name_what_differs_from_the_preset() -> None:
    case1 = preset_fields("case1")
    edited = case1.with_(alpha=(0.0, 0.0, 0.0), gain=0.1, rho=0.25)
    assert changed_fields(edited, case1) == ["α1", "K", "ρ"]
    assert changed_fields(preset_fields("case3"), case1) == ["α1", "α2", "α3"]
    assert changed_fields(case1.with_(schedule="constant"), case1) == ["target"]
    assert changed_fields(case1.with_(period_s=3.0), case1) == []  # not a sine: unused


def test_the_boxes_take_runconfig_s_own_bounds() -> None:
    """No bound of the view's own: α has none above (RunConfig has none), K ≤ 2 as in it."""
    import math

    from server.sim.config import RunConfig

    assert math.inf == ALPHA_MAX
    assert parse_alpha("1e9", 2) == 1e9
    assert RunConfig.model_json_schema()["properties"]["gain"]["maximum"] == GAIN_MAX


def test_the_method_and_feedforward_go_into_the_config_and_count_as_changes() -> None:
    from server.view.fields import changed_fields, config_from_fields, preset_fields

    case3 = preset_fields("case3")
    assert case3.method == "adaptive_wpinv" and case3.feedforward is False
    edited = case3.with_(method="adaptive_wln", feedforward=True)
    assert changed_fields(edited, case3) == ["method", "feed-forward"]
    config = config_from_fields(edited)
    assert config.method == "adaptive_wln" and config.feedforward is True
