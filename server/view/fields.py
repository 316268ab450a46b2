"""GUI values ↔ run configuration: log-scale α sliders, the target schedule, the next run."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from core import DEFAULT_METHOD
from server.sim.config import (
    PAPER_SCHEDULE,
    ConstantTarget,
    RunConfig,
    SineTarget,
    StepsTarget,
    Target,
    TargetStep,
    preset,
)
from server.validation import excerpt, one_line

__all__ = [
    "ALPHA_BOUNDS",
    "ALPHA_LOG_MAX",
    "ALPHA_LOG_MIN",
    "ALPHA_LOG_OFF",
    "ALPHA_MAX",
    "ALPHA_SLIDER_MAX",
    "DURATION_BOUNDS",
    "GAIN_BOUNDS",
    "GAIN_MAX",
    "PERIOD_BOUNDS",
    "RHO_BOUNDS",
    "SCHEDULES",
    "Bounds",
    "FieldError",
    "FieldValues",
    "Schedule",
    "alpha_to_slider",
    "changed_fields",
    "config_from_fields",
    "describe_error",
    "fields_from_config",
    "format_number",
    "gui_from_target",
    "parse_alpha",
    "parse_gain",
    "parse_number",
    "preset_fields",
    "round_sig",
    "schema_bounds",
    "slider_to_alpha",
    "target_from_gui",
]

ALPHA_LOG_MIN = -6.0
"""Smallest non-zero α on the slider: 10^-6."""
ALPHA_LOG_MAX = 1.0
"""Largest α on the slider: 10^1."""
ALPHA_LOG_OFF = -7.0
"""Slider position meaning α = 0 (the potential switched off): the far left, one decade below
`ALPHA_LOG_MIN`. The slider's value (shown in viser's box beside it) is log10 α on −6 … 1, and
exactly −7 at the far left, where α = 0."""


@dataclass(frozen=True)
class Bounds:
    """The range RunConfig allows for a number, read from its JSON schema.

    Attributes:
        lo, hi: the ends (−inf / inf: unbounded).
        lo_open, hi_open: the end itself is not allowed (``exclusiveMinimum`` …).
    """

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    @property
    def inclusive_lo(self) -> float | None:
        """The lowest allowed value for a GUI number field (None: open or unbounded)."""
        return None if self.lo_open or not math.isfinite(self.lo) else self.lo

    @property
    def inclusive_hi(self) -> float | None:
        """The highest allowed value for a GUI number field (None: open or unbounded)."""
        return None if self.hi_open or not math.isfinite(self.hi) else self.hi


def _bounds_of(schema: dict[str, Any]) -> Bounds:
    lo, hi, lo_open, hi_open = -math.inf, math.inf, False, False
    if "exclusiveMinimum" in schema:
        lo, lo_open = float(schema["exclusiveMinimum"]), True
    elif "minimum" in schema:
        lo = float(schema["minimum"])
    if "exclusiveMaximum" in schema:
        hi, hi_open = float(schema["exclusiveMaximum"]), True
    elif "maximum" in schema:
        hi = float(schema["maximum"])
    return Bounds(lo, hi, lo_open, hi_open)


def schema_bounds(model: type[BaseModel], name: str, item: int | None = None) -> Bounds:
    """The bounds of field ``name`` of ``model`` (of its ``item``-th entry for a tuple)."""
    prop = model.model_json_schema()["properties"][name]
    if item is not None:
        prop = prop["prefixItems"][item]
    for option in prop.get("anyOf", ()):  # Optional[...]: the non-null branch
        if option.get("type") != "null":
            prop = option
    return _bounds_of(prop)


ALPHA_BOUNDS = tuple(schema_bounds(RunConfig, "alpha", i) for i in range(3))
"""What RunConfig allows for α1, α2, α3 (each ≥ 0, no upper bound)."""
GAIN_BOUNDS = schema_bounds(RunConfig, "gain")
"""What RunConfig allows for K (0 < K ≤ 2: above 2 the loop diverges)."""
DURATION_BOUNDS = schema_bounds(RunConfig, "duration_s")
"""What RunConfig allows for the run length [s]."""
RHO_BOUNDS = schema_bounds(RunConfig, "rho")
"""What RunConfig allows for ρ [deg²]."""
PERIOD_BOUNDS = schema_bounds(SineTarget, "period_s")
"""What a sine target allows for its period [s]."""
ALPHA_SLIDER_MAX = 10.0
"""The α sliders' right end (10^1); larger weights are typed into the boxes."""
ALPHA_MAX = ALPHA_BOUNDS[0].hi
"""Largest α RunConfig accepts (none: inf) [-, deg², -]."""
GAIN_MAX = GAIN_BOUNDS.hi
"""Largest gain K RunConfig accepts (above 2 the loop diverges) [-]."""
ALPHA_LOG_STEP = 0.05
"""Slider resolution [decades]."""

Schedule = Literal["constant", "paper steps", "sine"]
SCHEDULES: tuple[Schedule, ...] = ("constant", "paper steps", "sine")
"""Target schedules the GUI offers: x_d = x(0) + A; the paper's schedule (0 → −A → +A → 0)
scaled so that its peak is |A|; x(0) + A sin(2π t / period)."""


def _paper_peak_px() -> float:
    """Largest |offset| of the paper's schedule [px]."""
    sched = PAPER_SCHEDULE.schedule
    assert isinstance(sched, StepsTarget)
    return max(abs(v) for step in sched.steps for v in step.offset_px)


def round_sig(value: float, digits: int = 3) -> float:
    """``value`` rounded to ``digits`` significant digits (0 stays 0)."""
    if value == 0 or not math.isfinite(value):
        return value
    return float(f"{value:.{digits}g}")


class FieldError(ValueError):
    """A GUI box holds text that is not a valid value; the message names the field and range.

    Attributes:
        field: the field's short name (``α1``, ``K``, …).
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def parse_number(text: str, name: str, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """The number typed into a GUI box: ``float(text)``, finite and within ``lo … hi``.

    Accepts what Python's ``float`` does ("2e-5", "1E9", " 0.5 ", "1_000").

    Args:
        text: the box's text.
        name: the field's short name, with its unit (``"α2 [deg²]"``), for the message.
        lo, hi: the allowed range (``hi`` included).
        lo_open: ``lo`` itself is not allowed (``lo < x``).

    Raises:
        FieldError: empty, not a number, not finite, or out of range; the message
            names the field and the allowed range.
    """
    short = name.split()[0]
    low = "<" if lo_open else "≤"
    if math.isfinite(hi):
        allowed = f"allowed {lo:g} {low} {short} ≤ {hi:g}"
    else:
        allowed = f"allowed {short} {'>' if lo_open else '≥'} {lo:g}"
    s = str(text).strip()
    if not s:
        raise FieldError(short, f"{name} is empty: type a number, {allowed}")
    try:
        x = float(s)
    except ValueError:
        raise FieldError(
            short, f"{name}: {s!r} is not a number ({allowed}; e.g. 0.5 or 2e-5)"
        ) from None
    if not math.isfinite(x):
        raise FieldError(short, f"{name}: {s!r} is not a finite number ({allowed})")
    if x < lo or x > hi or (lo_open and x == lo):
        raise FieldError(short, f"{name}: {s} is out of range ({allowed})")
    return x + 0.0  # −0 → 0


ALPHA_NAMES = ("α1 [-]", "α2 [deg²]", "α3 [-]")
"""Short names of the weights, with units, as the GUI's messages name them."""


def parse_alpha(text: str, i: int) -> float:
    """The weight α_{i+1} typed into its box (RunConfig's range: α ≥ 0; see `parse_number`)."""
    b = ALPHA_BOUNDS[i]
    return parse_number(text, ALPHA_NAMES[i], b.lo, b.hi, lo_open=b.lo_open)


def parse_gain(text: str) -> float:
    """The gain K typed into its box (RunConfig's range: 0 < K ≤ 2; see `parse_number`)."""
    b = GAIN_BOUNDS
    return parse_number(text, "K [-]", b.lo, b.hi, lo_open=b.lo_open)


def format_number(value: float) -> str:
    """The shortest text that reads back as ``value``: 0, 0.05, 2e-5, 1e9 (for the boxes)."""
    x = float(value)
    if x == 0:
        return "0"
    mantissa, sep, exponent = repr(x).partition("e")
    if mantissa.endswith(".0"):
        mantissa = mantissa[:-2]
    return f"{mantissa}e{int(exponent)}" if sep else mantissa


def alpha_to_slider(alpha: float) -> float:
    """Slider position (log10 α, clipped to −6 … 1) of a weight; 0 maps to `ALPHA_LOG_OFF`."""
    if alpha <= 0:
        return ALPHA_LOG_OFF
    pos = min(max(math.log10(alpha), ALPHA_LOG_MIN), ALPHA_LOG_MAX)
    return round(pos / ALPHA_LOG_STEP) * ALPHA_LOG_STEP


def slider_to_alpha(position: float) -> float:
    """The weight of a slider position: 10^position to 3 digits, 0 at or below `ALPHA_LOG_OFF`."""
    if position <= ALPHA_LOG_OFF + ALPHA_LOG_STEP / 2:
        return 0.0
    pos = min(max(position, ALPHA_LOG_MIN), ALPHA_LOG_MAX)
    return round_sig(10.0**pos)


def target_from_gui(schedule: str, amount_px: float, period_s: float, n_features: int) -> Target:
    """The target of the GUI's schedule and amount A [px] (the same A for every feature).

    Args:
        schedule: one of `SCHEDULES`.
        amount_px: constant offset, peak of the paper's schedule, or sine amplitude A [px].
        period_s: sine period [s] (sine only).
        n_features: number of features m.

    Raises:
        ValueError: unknown schedule, or a non-positive period for a sine.
    """
    a = [float(amount_px)] * n_features
    if schedule == "constant":
        return Target(schedule=ConstantTarget(offset_px=a))
    if schedule == "paper steps":
        paper = PAPER_SCHEDULE.schedule
        assert isinstance(paper, StepsTarget)
        scale = float(amount_px) / _paper_peak_px()
        steps = [
            TargetStep(t_s=st.t_s, offset_px=[st.offset_px[0] * scale + 0.0] * n_features)
            for st in paper.steps
        ]
        return Target(reference=PAPER_SCHEDULE.reference, schedule=StepsTarget(steps=steps))
    if schedule == "sine":
        if not period_s > 0:
            raise ValueError(f"sine period: must be > 0 s, got {period_s}")
        return Target(schedule=SineTarget(amplitude_px=a, period_s=period_s))
    raise ValueError(f"schedule: unknown {schedule!r}, use one of {', '.join(SCHEDULES)}")


def gui_from_target(target: Target) -> tuple[Schedule, float, float]:
    """(schedule, A [px], period [s]) that best shows a target in the GUI (first feature)."""
    s = target.schedule
    if isinstance(s, ConstantTarget):
        return "constant", float(s.offset_px[0]), 10.0
    if isinstance(s, SineTarget):
        return "sine", float(s.amplitude_px[0]), float(s.period_s)
    values = [float(st.offset_px[0]) for st in s.steps]
    peak = max(abs(v) for v in values)
    paper = PAPER_SCHEDULE.schedule
    assert isinstance(paper, StepsTarget)
    first = next((v for v in values if v != 0.0), 0.0)
    paper_first = next((st.offset_px[0] for st in paper.steps if st.offset_px[0] != 0.0), 1.0)
    sign = -1.0 if first * paper_first < 0 else 1.0
    return "paper steps", sign * peak, 10.0


@dataclass(frozen=True)
class FieldValues:
    """Everything the GUI sets; Start submits `config_from_fields` of it.

    Attributes:
        preset: name of the preset the run starts from.
        alpha: (α1 [-], α2 [deg²], α3 [-]).
        gain: K [-].
        schedule: target schedule (see `SCHEDULES`).
        target_px: the schedule's amount A [px].
        period_s: sine period [s].
        J0: Ĵ(0), features × active joints [px/deg].
        rho: ρ of eq. (3) [deg²].
        duration_s: run length [s].
        features: the features ('u'/'v'), rows of Ĵ(0).
        joints: the active joints (1-based), columns of Ĵ(0).
        method: the control method (docs/METHOD.md §Baselines), fixed for a run.
        feedforward: add J#·(x_d(k+1) − x_d(k)) to the command.
    """

    preset: str
    alpha: tuple[float, float, float]
    gain: float
    schedule: Schedule
    target_px: float
    period_s: float
    J0: tuple[tuple[float, ...], ...]
    rho: float
    duration_s: float
    features: tuple[str, ...] = ("v",)
    joints: tuple[int, ...] = (2, 6)
    method: str = DEFAULT_METHOD
    feedforward: bool = False

    def with_(self, **changes: Any) -> FieldValues:
        """A copy with ``changes``."""
        return replace(self, **changes)

    def target(self) -> Target:
        """The target these values describe."""
        return target_from_gui(self.schedule, self.target_px, self.period_s, len(self.features))


def fields_from_config(name: str, config: RunConfig) -> FieldValues:
    """The GUI values that show ``config`` (started from preset ``name``)."""
    schedule, amount, period = gui_from_target(config.target)
    return FieldValues(
        preset=name,
        alpha=(float(config.alpha[0]), float(config.alpha[1]), float(config.alpha[2])),
        gain=float(config.gain),
        schedule=schedule,
        target_px=amount,
        period_s=period,
        J0=tuple(tuple(float(v) for v in row) for row in (config.J0 or [])),
        rho=float(config.rho),
        duration_s=float(config.duration_s),
        features=tuple(str(f) for f in config.features),
        joints=tuple(int(j) for j in config.active_joints),
        method=str(config.method),
        feedforward=bool(config.feedforward),
    )


def preset_fields(name: str) -> FieldValues:
    """The GUI values of preset ``name`` (what the panel shows when it is picked).

    Raises:
        KeyError: unknown preset.
    """
    return fields_from_config(name, preset(name))


def changed_fields(values: FieldValues, reference: FieldValues) -> list[str]:
    """Names of the fields in which ``values`` differ from ``reference`` (e.g. its preset).

    Returns:
        In panel order, from: α1, α2, α3, K, target, Ĵ(0), ρ, duration, joints, method,
        feed-forward.
    """

    def same(a: float, b: float) -> bool:
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15)

    out = [
        f"α{i + 1}"
        for i, (a, b) in enumerate(zip(values.alpha, reference.alpha, strict=True))
        if not same(a, b)
    ]
    if not same(values.gain, reference.gain):
        out.append("K")
    target_same = (
        values.schedule == reference.schedule
        and same(values.target_px, reference.target_px)
        and (values.schedule != "sine" or same(values.period_s, reference.period_s))
    )
    if not target_same:
        out.append("target")
    shape_same = values.features == reference.features and values.joints == reference.joints
    j0_same = shape_same and all(
        same(a, b)
        for ra, rb in zip(values.J0, reference.J0, strict=True)
        for a, b in zip(ra, rb, strict=True)
    )
    if not j0_same:
        out.append("Ĵ(0)")
    if not same(values.rho, reference.rho):
        out.append("ρ")
    if not same(values.duration_s, reference.duration_s):
        out.append("duration")
    if not shape_same:
        out.append("joints")
    if values.method != reference.method:
        out.append("method")
    if values.feedforward != reference.feedforward:
        out.append("feed-forward")
    return out


def config_from_fields(values: FieldValues, *, pace: str = "realtime") -> RunConfig:
    """The config Start submits: the preset with the GUI's values, paced ``pace``.

    Raises:
        KeyError: unknown preset.
        pydantic.ValidationError: a value is invalid (names the field).
    """
    overrides: dict[str, object] = {
        "alpha": list(values.alpha),
        "gain": values.gain,
        "J0": [list(row) for row in values.J0] or None,  # empty: measured (J0_init explore)
        "rho": values.rho,
        "duration_s": values.duration_s,
        "pace": pace,
        "method": values.method,
        "feedforward": values.feedforward,
    }
    base = preset(values.preset)
    shown = fields_from_config(values.preset, base)
    target_fields = (values.schedule, values.target_px, values.period_s)
    if target_fields != (shown.schedule, shown.target_px, shown.period_s):
        overrides["target"] = values.target().model_dump()  # edited (else the preset's own)
    if list(values.joints) != base.active_joints or list(values.features) != base.features:
        overrides["active_joints"] = list(values.joints)  # the shape of the run shown
        overrides["features"] = list(values.features)
    return preset(values.preset, overrides)


def describe_error(exc: BaseException) -> str:
    """A one-line message for the GUI, naming the field (pydantic errors: each field's message)."""
    if isinstance(exc, ValidationError):
        return one_line(exc)
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    return excerpt(text) or type(exc).__name__
