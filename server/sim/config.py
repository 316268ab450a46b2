"""The one run configuration schema (pydantic) and the paper's presets.

The presets: docs/METHOD.md §The experiment.

The CLI, the REST API and the live view all build runs from :class:`RunConfig`.
Units are in every field's description and, where ambiguous, in its name.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    field_validator,
    model_validator,
)
from pydantic.types import Strict

JOINT_NAMES: tuple[str, ...] = ("s1", "s2", "s3", "e1", "e2", "w1", "w2")
"""PA10 joint names; joint number j (1-based) is ``JOINT_NAMES[j - 1]``."""

FEATURE_AXES = ("u", "v")
"""Image coordinates usable as features: u = column (right), v = row (down) [px]."""

FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]
"""A finite number: JSON ints are taken, strings ("1") and booleans are refused (strict)."""
NonNegFloat = Annotated[float, Strict(), Field(allow_inf_nan=False, ge=0.0)]
"""A finite number ≥ 0 (strict, like `FiniteFloat`)."""

_Float = Annotated[float, Strict()]
"""A number (strict: no string or boolean coercion); its own Field gives the range."""

TARGET_MARGIN_PX = 1.0e4
"""Bound on the features' own coordinates [px] used when a schedule is checked for overflow
(x_d = x(0) + offset with x(0) inside the image)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_assignment=True)


def _kind_required(schema: dict[str, Any]) -> None:
    """JSON schema: the discriminator ``kind`` must be sent (it has a default in Python)."""
    required = schema.setdefault("required", [])
    if "kind" not in required:
        required.insert(0, "kind")


class _Schedule(_Strict):
    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        validate_assignment=True,
        json_schema_extra=_kind_required,
    )


class TargetStep(_Strict):
    """From ``t_s`` on, the target is ``offset_px`` (per feature)."""

    t_s: _Float = Field(ge=0.0, allow_inf_nan=False, description="Time the step takes effect [s]")
    offset_px: list[FiniteFloat] = Field(min_length=1, description="Target per feature [px]")


class ConstantTarget(_Schedule):
    """A constant target."""

    kind: Literal["constant"] = "constant"
    offset_px: list[FiniteFloat] = Field(
        default_factory=lambda: [0.0], min_length=1, description="Target per feature [px]"
    )


class StepsTarget(_Schedule):
    """Piecewise-constant target: 0 before the first step, then each step's value."""

    kind: Literal["steps"] = "steps"
    steps: list[TargetStep] = Field(min_length=1, max_length=1000)

    @field_validator("steps")
    @classmethod
    def _sorted(cls, steps: list[TargetStep]) -> list[TargetStep]:
        times = [s.t_s for s in steps]
        if times != sorted(times):
            raise ValueError("steps: t_s must be non-decreasing")
        if len({len(s.offset_px) for s in steps}) != 1:
            raise ValueError("steps: every step needs the same number of offsets")
        return steps


class SineTarget(_Schedule):
    """``offset + amplitude · sin(2π t / period + phase)`` per feature."""

    kind: Literal["sine"] = "sine"
    amplitude_px: list[FiniteFloat] = Field(min_length=1, description="Amplitude [px]")
    period_s: _Float = Field(gt=0.0, allow_inf_nan=False, description="Period [s]")
    offset_px: list[FiniteFloat] | None = Field(default=None, description="Mean [px]")
    phase_deg: FiniteFloat = Field(default=0.0, description="Phase [deg]")

    @model_validator(mode="after")
    def _lengths(self) -> SineTarget:
        if self.offset_px is not None and len(self.offset_px) != len(self.amplitude_px):
            raise ValueError(
                f"offset_px: needs one value per amplitude ({len(self.amplitude_px)}), "
                f"got {len(self.offset_px)}"
            )
        return self


TargetSchedule = Annotated[ConstantTarget | StepsTarget | SineTarget, Field(discriminator="kind")]


class Target(_Strict):
    """The desired features x_d(t) [px]."""

    reference: Literal["initial", "absolute"] = Field(
        default="initial",
        description="'initial': values are offsets [px] from the features at t = 0; "
        "'absolute': values are image coordinates [px]",
    )
    schedule: TargetSchedule = Field(default_factory=ConstantTarget)

    def width(self) -> int:
        """Number of features the schedule gives values for."""
        s = self.schedule
        if isinstance(s, StepsTarget):
            return len(s.steps[0].offset_px)
        if isinstance(s, SineTarget):
            return len(s.amplitude_px)
        return len(s.offset_px)

    def value_px(self, t_s: float, initial_px: list[float]) -> list[float]:
        """x_d(t) [px], one value per feature."""
        s = self.schedule
        if isinstance(s, ConstantTarget):
            rel = list(s.offset_px)
        elif isinstance(s, StepsTarget):
            rel = [0.0] * len(s.steps[0].offset_px)
            for step in s.steps:
                if t_s + 1e-9 >= step.t_s:
                    rel = list(step.offset_px)
        else:
            base = s.offset_px or [0.0] * len(s.amplitude_px)
            ph = math.radians(s.phase_deg)
            rel = [
                b + a * math.sin(2 * math.pi * t_s / s.period_s + ph)
                for a, b in zip(s.amplitude_px, base, strict=True)
            ]
        if self.reference == "absolute":
            return rel
        return [x0 + r for x0, r in zip(initial_px, rel, strict=True)]

    def check_evaluable(self, t_end_s: float) -> None:
        """Raise ValueError unless x_d(t) is finite for every t in 0 … ``t_end_s`` [s].

        The check is exact, not sampled: a sine's phase 2π t / period + phase grows with t,
        so it is finite on the whole run when it is finite at ``t_end_s``; its value then
        stays within |offset| + |amplitude|. The schedule is also evaluated (as the run
        does) at both ends. Feature coordinates x(0) are taken as at most
        `TARGET_MARGIN_PX` in size.
        """
        s = self.schedule
        if isinstance(s, SineTarget):
            phase = 2 * math.pi * t_end_s / s.period_s + math.radians(s.phase_deg)
            if not math.isfinite(phase):
                raise ValueError(
                    f"target: the sine's phase 2π·t/period_s overflows before the run ends "
                    f"(period_s {s.period_s:.6g} s, duration {t_end_s:g} s): use a longer period"
                )
            base = s.offset_px or [0.0] * len(s.amplitude_px)
            peaks = [abs(b) + abs(a) for a, b in zip(s.amplitude_px, base, strict=True)]
        elif isinstance(s, StepsTarget):
            peaks = [abs(v) for step in s.steps for v in step.offset_px]
        else:
            peaks = [abs(v) for v in s.offset_px]
        if not all(math.isfinite(p + TARGET_MARGIN_PX) for p in peaks):
            raise ValueError("target: its values overflow to infinity [px]")
        zeros = [0.0] * self.width()
        for t_s in (0.0, t_end_s):
            try:
                values = self.value_px(t_s, zeros)
            except (ValueError, OverflowError, ArithmeticError) as exc:
                raise ValueError(f"target: cannot be evaluated at t = {t_s:g} s ({exc})") from exc
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"target: not finite at t = {t_s:g} s")

    def change_times_s(self) -> list[float]:
        """Times at which the target jumps [s] (0 for constant/sine)."""
        if isinstance(self.schedule, StepsTarget):
            return [0.0, *(s.t_s for s in self.schedule.steps)]
        return [0.0]


class TrackerConfig(_Strict):
    """Template tracker of the vision feature source."""

    template_size_px: StrictInt = Field(default=32, ge=8, le=128, description="Template side [px]")
    search_margin_px: StrictInt = Field(
        default=24, ge=2, le=200, description="Search window margin around the last position [px]"
    )
    lost_threshold: FiniteFloat = Field(
        default=0.6,
        ge=0.0,
        le=1.0,
        description="Correlation score below which the target is lost [-]",
    )


class RunConfig(_Strict):
    """Everything that defines a run. Angles in degrees, features in pixels."""

    active_joints: list[StrictInt] = Field(
        default_factory=lambda: [2, 6],
        min_length=1,
        max_length=7,
        description="Controlled PA10 joints, 1-based (1=S1 … 7=W2); the others are held",
    )
    features: list[Literal["u", "v"]] = Field(
        default_factory=lambda: ["v"],  # type: ignore[arg-type]
        min_length=1,
        max_length=2,
        description="Image coordinates used as features: 'u' column (right) [px], "
        "'v' row (down) [px]",
    )
    J0: list[list[FiniteFloat]] = Field(
        default_factory=lambda: [[-10.0, -1.0]],
        description="Initial Jacobian estimate Ĵ(0), features × active joints [px/deg]",
    )
    rho: FiniteFloat = Field(default=0.5, gt=0.0, description="ρ of eq. (3) [deg²]")
    estimator: Literal["broyden", "rls"] = Field(
        default="broyden", description="'broyden': fixed W (the paper's); 'rls': W a covariance"
    )
    W_diag: list[NonNegFloat] | None = Field(
        default=None,
        description="Diagonal of W (broyden) or of P(0) (rls), one per active joint [-]; "
        "default all ones",
    )
    forgetting: FiniteFloat = Field(
        default=1.0, gt=0.0, le=1.0, description="Forgetting factor λ of the rls mode [-]"
    )
    gain: FiniteFloat = Field(
        default=0.05,
        gt=0.0,
        le=2.0,
        description="Gain K of eq. (7) [-] (per sample; above 2 the loop diverges even with "
        "a perfect Ĵ)",
    )
    alpha: tuple[NonNegFloat, NonNegFloat, NonNegFloat] = Field(
        default=(1.0, 0.0, 0.0),
        description="(α1, α2, α3): weights of Φ1 [-], Φ2 [deg²], Φ3 [-] in eq. (13)",
    )
    joint_ranges_deg: dict[str, tuple[FiniteFloat, FiniteFloat]] = Field(
        default_factory=lambda: {"w1": (47.0, 53.0)},
        description="Ranges for Φ2 by joint name (s1 … w2): (min, max) [deg]; "
        "active joints without an entry have no range",
    )
    eps2: FiniteFloat = Field(default=1e-3, gt=0.0, description="ε2 of Φ2 [1/deg²]")
    eps3: FiniteFloat = Field(default=1e-6, gt=0.0, description="ε3 of Φ3 [N²·m²·s]")
    epsilon: FiniteFloat = Field(default=1e-9, gt=0.0, description="Regulariser ε of Φ [-]")
    phi2_cap: FiniteFloat = Field(default=1e6, gt=0.0, description="Largest Φ2 weight [1/deg²]")
    strict_limits: StrictBool = Field(
        default=False, description="Scale each step so no ranged joint crosses its limit"
    )
    target: Target = Field(default_factory=Target, description="Desired features x_d(t) [px]")
    control_period_s: FiniteFloat = Field(
        default=0.034, ge=0.002, le=1.0, description="Visual servo period T [s]"
    )
    physics_timestep_s: FiniteFloat = Field(
        default=0.001, ge=1e-4, le=0.01, description="MuJoCo timestep [s]"
    )
    duration_s: FiniteFloat = Field(default=30.0, gt=0.0, le=3600.0, description="Run length [s]")
    pace: Literal["realtime", "fast"] = Field(
        default="fast",
        description="'realtime': deadline-paced at 1× wall clock; 'fast': as fast as possible",
    )
    feature_source: Literal["vision", "projection"] = Field(
        default="vision",
        description="'vision': rendered image + template tracking; 'projection': pinhole "
        "projection (ground truth)",
    )
    image_width_px: StrictInt = Field(
        default=320, ge=64, le=640, description="Hand image width [px] (≤ the model's 640)"
    )
    image_height_px: StrictInt = Field(
        default=240, ge=48, le=480, description="Hand image height [px] (≤ the model's 480)"
    )
    tracker: TrackerConfig = Field(
        default_factory=TrackerConfig, description="Template tracker of the vision source"
    )
    noise_px: FiniteFloat = Field(default=0.0, ge=0.0, le=50.0, description="Pixel noise σ [px]")
    latency_frames: StrictInt = Field(
        default=0, ge=0, le=10, description="Feature latency [control periods]"
    )
    settle_tolerance_px: FiniteFloat = Field(
        default=1.0, gt=0.0, description="|e| below which the loop counts as settled [px]"
    )
    seed: StrictInt = Field(default=0, ge=0, description="Seed of the pixel-noise generator")

    @field_validator("active_joints")
    @classmethod
    def _joints(cls, joints: list[int]) -> list[int]:
        for j in joints:
            if not 1 <= j <= 7:
                raise ValueError(f"unknown joint {j}: PA10 joints are 1 … 7")
        if len(set(joints)) != len(joints):
            raise ValueError(f"joints must be distinct, got {joints}")
        return sorted(joints)

    @field_validator("features")
    @classmethod
    def _features(cls, features: list[str]) -> list[str]:
        if len(set(features)) != len(features):
            raise ValueError(f"features must be distinct, got {features}")
        return features

    @field_validator("joint_ranges_deg")
    @classmethod
    def _ranges(cls, ranges: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        for name, (lo, hi) in ranges.items():
            if name not in JOINT_NAMES:
                raise ValueError(f"unknown joint {name!r}: use one of {', '.join(JOINT_NAMES)}")
            if lo >= hi:
                raise ValueError(f"{name}: min must be < max, got min={lo} ≥ max={hi}")
        return ranges

    @model_validator(mode="after")
    def _consistent(self) -> RunConfig:
        m, n = len(self.features), len(self.active_joints)
        if m >= n + 1:
            raise ValueError(f"features: need at most {n} features for {n} active joints")
        if len(self.J0) != m or any(len(row) != n for row in self.J0):
            raise ValueError(
                f"J0: expected {m} row(s) × {n} column(s) (features × active_joints), "
                f"got {[len(r) for r in self.J0]}"
            )
        for i, row in enumerate(self.J0):
            if not any(row):
                raise ValueError(f"J0: row {i + 1} is all zeros: Ĵ(0) must move the feature")
        if self.phi2_cap <= self.eps2:
            raise ValueError(f"phi2_cap: must be > eps2 ({self.phi2_cap} ≤ {self.eps2})")
        if self.W_diag is not None and not any(self.W_diag):
            raise ValueError("W_diag: all zeros would keep Ĵ from ever learning")
        if self.W_diag is not None and len(self.W_diag) != n:
            raise ValueError(f"W_diag: expected {n} values, got {len(self.W_diag)}")
        active_names = {JOINT_NAMES[j - 1] for j in self.active_joints}
        for name in self.joint_ranges_deg:
            if name not in active_names:
                raise ValueError(
                    f"joint_ranges_deg: {name!r} is not an active joint "
                    f"(active: {', '.join(sorted(active_names))})"
                )
        if self.target.width() != m:
            raise ValueError(f"target: the schedule gives {self.target.width()} value(s), need {m}")
        self.target.check_evaluable(self.n_cycles * self.control_period_s)
        ratio = self.control_period_s / self.physics_timestep_s
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                "control_period_s: must be a whole number of physics_timestep_s "
                f"({self.control_period_s} / {self.physics_timestep_s} = {ratio:.4g})"
            )
        if self.tracker.template_size_px + 2 * self.tracker.search_margin_px > min(
            self.image_width_px, self.image_height_px
        ):
            raise ValueError("tracker: template + 2·search margin must fit in the image")
        return self

    @property
    def active_joint_names(self) -> list[str]:
        """Names of the active joints, in order."""
        return [JOINT_NAMES[j - 1] for j in self.active_joints]

    @property
    def n_cycles(self) -> int:
        """Number of control cycles in the run."""
        return round(self.duration_s / self.control_period_s)


def staircase(
    step_px: float = 10.0, dwell_s: float = 1.0, amplitude_px: float = 60.0, start_s: float = 1.0
) -> Target:
    """A staircase target 0 → −A → +A → 0 [px] in steps of ``step_px`` every ``dwell_s`` [s].

    The first step is at ``start_s`` [s]; the last (back to 0) at
    ``start_s + (4·A/step − 1)·dwell_s``. Values are offsets from the features at t = 0.

    Raises:
        ValueError: ``amplitude_px`` is not a whole positive multiple of ``step_px``.
    """
    n = round(amplitude_px / step_px)
    if n < 1 or abs(n * step_px - amplitude_px) > 1e-9:
        raise ValueError(f"amplitude_px={amplitude_px} is not a multiple of step_px={step_px}")
    levels = (
        [-step_px * i for i in range(1, n + 1)]
        + [-amplitude_px + step_px * i for i in range(1, 2 * n + 1)]
        + [amplitude_px - step_px * i for i in range(1, n + 1)]
    )
    steps = [
        TargetStep(t_s=round(start_s + i * dwell_s, 6), offset_px=[float(v)])
        for i, v in enumerate(levels)
    ]
    return Target(schedule=StepsTarget(steps=steps))


PAPER_SCHEDULE = staircase()
"""Staircase 0 → −60 → +60 → 0 px in 10 px steps every 1 s (1 s … 24 s), then held to 30 s.

±60 px needs about ±10° of W1 alone (|J_W1| ≈ 5.9 px/deg), i.e. ≈ 20° of travel
against W1's 6° range (47–53°), so CASE 3 must hand the task to S2 at the limits.
Small steps keep each command small (≈ 0.1° of W1 per cycle), so a discrete step
crosses a limit by little before Φ2 bites (docs/METHOD.md §Joint limits).
"""

_PAPER = {
    "J0": [[-10.0, -1.0]],
    "rho": 0.5,
    "gain": 0.05,
    "joint_ranges_deg": {"w1": (47.0, 53.0)},
    "target": PAPER_SCHEDULE,
    "duration_s": 30.0,
}

PRESETS: dict[str, tuple[str, RunConfig]] = {
    "case1": (
        "Paper CASE 1: Φ = Φ1 (manipulability). Least-norm sharing, set by Ĵ(0): mostly S2.",
        RunConfig(alpha=(1.0, 0.0, 0.0), **_PAPER),  # type: ignore[arg-type]
    ),
    "case2": (
        "Paper CASE 2: Φ = Φ3 (torque). The lightly loaded wrist W1 takes the task.",
        RunConfig(alpha=(0.0, 0.0, 1.0), **_PAPER),  # type: ignore[arg-type]
    ),
    "case3": (
        "Paper CASE 3: Φ = 2e-5 Φ2 + Φ3. W1 works near the middle of 47–53°, S2 near its limits.",
        RunConfig(alpha=(0.0, 2.0e-5, 1.0), **_PAPER),  # type: ignore[arg-type]
    ),
}
"""name → (description, config) of the paper's three cases (docs/METHOD.md §The experiment)."""


def preset(name: str, overrides: dict[str, object] | None = None) -> RunConfig:
    """The preset ``name`` with ``overrides`` (top-level fields) applied and validated.

    Raises:
        KeyError: unknown preset (message lists the known ones).
        pydantic.ValidationError: an override is invalid (names the field).
    """
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}: use one of {', '.join(PRESETS)}")
    base = PRESETS[name][1].model_dump()
    base.update(overrides or {})
    return RunConfig.model_validate(base)


def parse_set_option(text: str) -> tuple[str, object]:
    """Parse a CLI ``key=value`` (value as JSON when possible, else a string)."""
    import json

    if "=" not in text:
        raise ValueError(f"--set expects key=value, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value: object = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value
