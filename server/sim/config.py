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

PA10_RANGE_DEG: dict[str, tuple[float, float]] = {
    "s1": (-177.0, 177.0),
    "s2": (-94.0, 94.0),
    "s3": (-174.0, 174.0),
    "e1": (-137.0, 137.0),
    "e2": (-255.0, 255.0),
    "w1": (-165.0, 165.0),
    "w2": (-255.0, 255.0),
}
"""The PA10-7C's mechanical joint ranges [deg] (models/pa10/README.md; the model's limits)."""

SOFT_LIMIT_MARGIN_DEG = 5.0
"""How far inside the mechanical stops the presets' Φ2 ranges end [deg] (software limits)."""


def soft_ranges(margin_deg: float = SOFT_LIMIT_MARGIN_DEG) -> dict[str, tuple[float, float]]:
    """The PA10's ranges, each end moved ``margin_deg`` inward [deg]."""
    return {n: (lo + margin_deg, hi - margin_deg) for n, (lo, hi) in PA10_RANGE_DEG.items()}


FEATURE_AXES = ("u", "v")
"""Image coordinates of a point: u = column (right), v = row (down) [px]."""

MARKER_POINTS: tuple[str, ...] = ("center", "c0", "c1", "c2", "c3")
"""Points of the target marker usable as features: its centre and its four outer
corners in ArUco's order (c0 top left of the marker image, then clockwise)."""

MAX_FEATURES = len(MARKER_POINTS) * len(FEATURE_AXES)
"""Most features a run can have (every point's u and v)."""


def parse_feature(name: str) -> tuple[str, str]:
    """``(point, axis)`` of a feature name.

    ``"u"`` and ``"v"`` are the marker centre's (the paper's feature is ``"v"``);
    ``"<point>.<axis>"`` names any point of `MARKER_POINTS`, e.g. ``"c0.u"``.

    Raises:
        ValueError: not a feature name (the message lists the valid forms).
    """
    point, _, axis = name.rpartition(".")
    if not point and "." not in name:
        point = "center"
    if point not in MARKER_POINTS or axis not in FEATURE_AXES:
        raise ValueError(
            f"unknown feature {name!r}: use 'u', 'v' (the marker centre) or "
            f"'<point>.<axis>' with point one of {', '.join(MARKER_POINTS)} and axis u or v"
        )
    return point, axis


def feature_points(features: list[str]) -> list[str]:
    """The marker points the features use, in order of first use (no repeats)."""
    out: list[str] = []
    for f in features:
        point = parse_feature(f)[0]
        if point not in out:
            out.append(point)
    return out


FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]
"""A finite number: JSON ints are taken, strings ("1") and booleans are refused (strict)."""
NonNegFloat = Annotated[float, Strict(), Field(allow_inf_nan=False, ge=0.0)]
"""A finite number ≥ 0 (strict, like `FiniteFloat`)."""

_Float = Annotated[float, Strict()]
"""A number (strict: no string or boolean coercion); its own Field gives the range."""

TARGET_MARGIN_PX = 1.0e4
"""Bound on the features' own coordinates [px] used when a schedule is checked for overflow
(x_d = x(0) + offset with x(0) inside the image)."""

MethodName = Literal[
    "adaptive_wpinv",
    "adaptive_pinv",
    "adaptive_gradient_projection",
    "adaptive_wln",
    "calibrated_ibvs",
]
"""Names of the control methods (``core.methods.method_names()``, the paper's first)."""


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
    """The tracker of the vision feature source."""

    kind: Literal["auto", "template", "aruco"] = Field(
        default="auto",
        description="'template': correlation of a patch cut around the marker centre at t = 0 "
        "(the paper's; the centre only, not rotation-robust); 'aruco': the ArUco marker "
        "detected and decoded in every image (centre and corners, rotation- and scale-robust); "
        "'auto': template for the paper's set-up (the centre's features, W2 not active), "
        "else aruco",
    )
    antialias: StrictBool | None = Field(
        default=None,
        description="Render the hand image with 4× multisampling (edges shaded by pixel "
        "coverage, as a real sensor); default: on for 'aruco', off for 'template'",
    )
    template_size_px: StrictInt = Field(default=32, ge=8, le=128, description="Template side [px]")
    search_margin_px: StrictInt = Field(
        default=24, ge=2, le=200, description="Search window margin around the last position [px]"
    )
    lost_threshold: FiniteFloat = Field(
        default=0.6,
        ge=0.0,
        le=1.0,
        description="Score below which the target is lost [-]: the correlation peak "
        "('template') or how well the marker's cells match ('aruco')",
    )

    def resolved_kind(self, features: list[str], active_joints: list[int]) -> str:
        """'template' or 'aruco': ``kind``, with 'auto' resolved for these features and joints."""
        if self.kind != "auto":
            return self.kind
        paper = feature_points(features) == ["center"] and 7 not in active_joints
        return "template" if paper else "aruco"


class Interval(_Strict):
    """A time interval [t_start_s, t_end_s) of simulated time."""

    t_start_s: NonNegFloat = Field(description="Start [s]")
    t_end_s: NonNegFloat = Field(description="End (exclusive) [s]")

    @model_validator(mode="after")
    def _ordered(self) -> Interval:
        if self.t_end_s <= self.t_start_s:
            raise ValueError(f"t_end_s: must be > t_start_s ({self.t_end_s} ≤ {self.t_start_s})")
        return self


class LightChange(_Strict):
    """From ``t_s`` on, the hand image's brightness is scaled by ``gain``."""

    t_s: NonNegFloat = Field(description="Time the change takes effect [s]")
    gain: FiniteFloat = Field(gt=0.0, le=4.0, description="Brightness factor [-] (1 = unchanged)")


class CameraFaults(_Strict):
    """Faults of the hand camera, for every feature source (seeded by ``RunConfig.seed``).

    While a feature is missing (a dropped frame, the marker occluded, the tracker lost)
    the controller holds still and Ĵ is not updated; the run ends as lost only when the
    feature has been missing for longer than ``lost_timeout_s``.
    """

    drop_probability: FiniteFloat = Field(
        default=0.0, ge=0.0, lt=1.0, description="Probability that a frame is dropped [-]"
    )
    occlusions: list[Interval] = Field(
        default_factory=list,
        max_length=100,
        description="Intervals in which an occluder hides the marker [s]",
    )
    motion_blur: FiniteFloat = Field(
        default=0.0,
        ge=0.0,
        le=1.0,
        description="Exposure as a fraction of the control period [-]: the image is "
        "smeared along the marker's image motion over that time (vision only)",
    )
    light_changes: list[LightChange] = Field(
        default_factory=list,
        max_length=100,
        description="Brightness changes of the hand image (vision only)",
    )
    lost_timeout_s: NonNegFloat = Field(
        default=1.0,
        le=60.0,
        description="How long a feature may be missing before the run ends as lost [s] "
        "(0: at the first missing cycle)",
    )

    @field_validator("light_changes")
    @classmethod
    def _light_sorted(cls, changes: list[LightChange]) -> list[LightChange]:
        times = [c.t_s for c in changes]
        if times != sorted(times):
            raise ValueError("light_changes: t_s must be non-decreasing")
        return changes

    def light_gain(self, t_s: float) -> float:
        """Brightness factor at time ``t_s`` [-]."""
        gain = 1.0
        for c in self.light_changes:
            if t_s + 1e-9 >= c.t_s:
                gain = c.gain
        return gain

    def occluded(self, t_s: float) -> bool:
        """Whether an occlusion is active at ``t_s`` [s]."""
        return any(o.t_start_s <= t_s + 1e-9 < o.t_end_s for o in self.occlusions)


class JacobianInit(_Strict):
    """How Ĵ(0) is set: given (``J0``) or measured by an exploratory motion at t = 0."""

    kind: Literal["given", "explore"] = Field(
        default="given",
        description="'given': Ĵ(0) = J0; 'explore': before servoing, each active joint in turn "
        "moves by +step_deg for one period and back; Ĵ(0)'s column for that joint is the "
        "features' change divided by the joint's measured motion (the mean of both moves); "
        "these cycles are part of the run's samples",
    )
    step_deg: FiniteFloat = Field(
        default=0.5, gt=0.0, le=5.0, description="Exploratory step per joint [deg]"
    )


class RunConfig(_Strict):
    """Everything that defines a run. Angles in degrees, features in pixels."""

    active_joints: list[StrictInt] = Field(
        default_factory=lambda: [2, 6],
        min_length=1,
        max_length=7,
        description="Controlled PA10 joints, 1-based (1=S1 … 7=W2); the others are held",
    )
    features: list[str] = Field(
        default_factory=lambda: ["v"],
        min_length=1,
        max_length=MAX_FEATURES,
        description="Image coordinates used as features [px]: 'u' column (right) and 'v' row "
        "(down) of the marker centre, or '<point>.<axis>' for any marker point: "
        "center, c0 … c3 (its corners, c0 top left, clockwise) and u or v, e.g. 'c0.u'",
    )
    J0: list[list[FiniteFloat]] | None = Field(
        default_factory=lambda: [[-10.0, -1.0]],
        description="Initial Jacobian estimate Ĵ(0), features × active joints [px/deg]; "
        "null when J0_init.kind is 'explore'",
    )
    J0_init: JacobianInit = Field(
        default_factory=JacobianInit, description="Ĵ(0) given (J0) or measured at t = 0"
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
    start_deg: dict[str, FiniteFloat] = Field(
        default_factory=dict,
        description="Start angles by joint name (s1 … w2) [deg], replacing the home posture's; "
        "the target board moves with the hand camera, so the first image is the same",
    )
    method: MethodName = Field(
        default="adaptive_wpinv",
        description="Control law (docs/METHOD.md §Baselines): 'adaptive_wpinv' the paper's "
        "weighted pseudo-inverse; 'adaptive_pinv' the same Ĵ with Φ = I; "
        "'adaptive_gradient_projection' Liégeois's null-space descent of a joint-range "
        "criterion; 'adaptive_wln' Chan–Dubey weighted least norm; 'calibrated_ibvs' an "
        "oracle given the true image Jacobian",
    )
    feedforward: StrictBool = Field(
        default=False,
        description="Add J#·(x_d(k+1) − x_d(k)) to the command, so a moving target is "
        "tracked without lag (every method)",
    )
    k_H_deg2: NonNegFloat = Field(
        default=5.0,
        description="Null-space gain k_H of adaptive_gradient_projection [deg² per period]",
    )
    wln_cap: FiniteFloat = Field(
        default=1e6, gt=1.0, description="Largest Chan–Dubey weight of adaptive_wln [-]"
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
        default_factory=TrackerConfig, description="Tracker of the vision source"
    )
    camera_faults: CameraFaults = Field(
        default_factory=CameraFaults,
        description="Dropped frames, occlusions, blur, light changes; the lost timeout",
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
        seen: dict[tuple[str, str], str] = {}
        for f in features:
            key = parse_feature(f)
            if key in seen:
                same = "" if seen[key] == f else f" ({seen[key]!r} and {f!r} are the same)"
                raise ValueError(f"features must be distinct, got {features}{same}")
            seen[key] = f
        return features

    @model_validator(mode="before")
    @classmethod
    def _explore_drops_default_j0(cls, data: Any) -> Any:
        """With J0_init 'explore' and no J0 given, J0 is null (not the paper's default)."""
        if isinstance(data, dict) and "J0" not in data:
            init = data.get("J0_init")
            kind = init.get("kind") if isinstance(init, dict) else getattr(init, "kind", None)
            if kind == "explore":
                data = {**data, "J0": None}
        return data

    @field_validator("joint_ranges_deg")
    @classmethod
    def _ranges(cls, ranges: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        for name, (lo, hi) in ranges.items():
            if name not in JOINT_NAMES:
                raise ValueError(f"unknown joint {name!r}: use one of {', '.join(JOINT_NAMES)}")
            if lo >= hi:
                raise ValueError(f"{name}: min must be < max, got min={lo} ≥ max={hi}")
        return ranges

    @field_validator("start_deg")
    @classmethod
    def _start(cls, start: dict[str, float]) -> dict[str, float]:
        for name, value in start.items():
            if name not in PA10_RANGE_DEG:
                raise ValueError(f"unknown joint {name!r}: use one of {', '.join(JOINT_NAMES)}")
            lo, hi = PA10_RANGE_DEG[name]
            if not lo <= value <= hi:
                raise ValueError(f"{name}: {value} deg is outside the PA10's range [{lo}, {hi}]")
        return start

    @model_validator(mode="after")
    def _consistent(self) -> RunConfig:
        m, n = len(self.features), len(self.active_joints)
        if m >= n + 1:
            raise ValueError(f"features: need at most {n} features for {n} active joints")
        if self.J0_init.kind == "explore":
            if self.J0 is not None:
                raise ValueError("J0: must be null when J0_init.kind is 'explore' (it is measured)")
        elif self.J0 is None:
            raise ValueError("J0: required (features × active_joints) unless J0_init is explore")
        elif len(self.J0) != m or any(len(row) != n for row in self.J0):
            raise ValueError(
                f"J0: expected {m} row(s) × {n} column(s) (features × active_joints), "
                f"got {[len(r) for r in self.J0]}"
            )
        else:
            for i, row in enumerate(self.J0):
                if not any(row):
                    raise ValueError(f"J0: row {i + 1} is all zeros: Ĵ(0) must move the feature")
        if (
            self.feature_source == "vision"
            and self.tracker_kind == "template"
            and self.feature_points != ["center"]
        ):
            corner = next(f for f in self.features if parse_feature(f)[0] != "center")
            raise ValueError(
                f"features: {corner!r} needs tracker.kind 'aruco' (the template tracker "
                "follows the marker centre only)"
            )
        if self.strict_limits and self.method != "adaptive_wpinv":
            raise ValueError(
                f"strict_limits: only the adaptive_wpinv method has a strict-limit mode "
                f"(method is {self.method!r})"
            )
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
    def tracker_kind(self) -> str:
        """The vision tracker in use: 'template' or 'aruco' (``tracker.kind`` resolved)."""
        return self.tracker.resolved_kind(self.features, self.active_joints)

    @property
    def multisample(self) -> bool:
        """Whether the hand image is rendered with multisampling (``tracker.antialias``)."""
        aa = self.tracker.antialias
        return self.tracker_kind == "aruco" if aa is None else aa

    @property
    def feature_points(self) -> list[str]:
        """The marker points the features use, in order of first use."""
        return feature_points(self.features)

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


ARM7_ALPHA = (0.0, 1.0, 1.0)
"""(α1, α2, α3) of the 7-joint presets: Φ2 on every joint plus Φ3."""


def _arm7(**kw: object) -> RunConfig:
    base: dict[str, object] = {
        "active_joints": [1, 2, 3, 4, 5, 6, 7],
        "features": ["center.u", "center.v"],
        "J0": None,
        "J0_init": JacobianInit(kind="explore", step_deg=0.5),
        "alpha": ARM7_ALPHA,
        "eps2": 1e-7,
        "joint_ranges_deg": soft_ranges(),
        "tracker": TrackerConfig(kind="aruco"),
        "gain": 0.1,
        "duration_s": 12.0,
        "target": Target(
            schedule=StepsTarget(
                steps=[
                    TargetStep(t_s=1.0, offset_px=[-40.0, 30.0]),
                    TargetStep(t_s=6.0, offset_px=[40.0, -30.0]),
                ]
            )
        ),
    }
    base.update(kw)
    return RunConfig.model_validate(base)


def _pose_offsets(shift_px: tuple[float, float], roll_deg: float, scale: float) -> list[float]:
    """Offsets [px] of c0, c1, c2 (u, v each) for a similarity motion of the marker at home.

    The home image of the corners (models/pa10/README.md): a 57.6 px square centred on
    the principal point (159.5, 119.5).
    """
    centre = (159.5, 119.5)
    half = 28.8
    home = [(-half, -half), (half, -half), (half, half)]
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    out: list[float] = []
    for du, dv in home:
        u = centre[0] + shift_px[0] + scale * (c * du - s * dv)
        v = centre[1] + shift_px[1] + scale * (s * du + c * dv)
        out += [round(u - centre[0] - du, 2), round(v - centre[1] - dv, 2)]
    return out


PRESETS["arm7_point"] = (
    "All 7 joints on the marker centre's u and v (5 spare joints); Ĵ(0) measured by a "
    "0.5° exploratory move of each joint; Φ = Φ2 (the PA10's ranges less 5°) + Φ3. "
    "Watch: the light, torque-free joints (S1, S3, E2, W2) share the motion, S2 and E1 "
    "(the gravity-loaded) barely move; every joint stays far inside its range.",
    _arm7(),
)
PRESETS["arm7_pose"] = (
    "All 7 joints on three marker corners (c0, c1, c2: u and v each, 6 features, the "
    "marker's pose; 1 spare joint): the target shifts and rolls by 10°. Watch: W2 takes "
    "the roll; Ĵ against J (6×7): two of its six singular values are below 0.03 px/deg "
    "(a 0.12 m marker at 0.6 m shows depth and tilt poorly), so targets off the "
    "reachable set make large commands.",
    _arm7(
        features=["c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v"],
        target=Target(
            schedule=StepsTarget(
                steps=[
                    TargetStep(t_s=1.0, offset_px=_pose_offsets((-15.0, 10.0), 10.0, 1.0)),
                    TargetStep(t_s=6.0, offset_px=_pose_offsets((10.0, -10.0), -10.0, 1.0)),
                ]
            )
        ),
    ),
)
PRESETS["arm7_limits"] = (
    "arm7_point started with W2 at 244°, 6° short of its Φ2 limit (250°); the target moves "
    "90 px left. W2 spends the least torque, so Φ3 alone would hand it the task and run it "
    "to its mechanical stop (255°). Watch: with Φ2 (α2 = 1) W2 turns back before 250° "
    "and W1/E2 take over; set alpha=[0,0,1] and W2 leaves its range.",
    _arm7(
        start_deg={"w2": 244.0},
        target=Target(schedule=StepsTarget(steps=[TargetStep(t_s=1.0, offset_px=[-90.0, 0.0])])),
        duration_s=8.0,
    ),
)


def preset(name: str, overrides: dict[str, object] | None = None) -> RunConfig:
    """The preset ``name`` with ``overrides`` (top-level fields) applied and validated.

    Raises:
        KeyError: unknown preset (message lists the known ones).
        pydantic.ValidationError: an override is invalid (names the field).
    """
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}: use one of {', '.join(PRESETS)}")
    base = PRESETS[name][1].model_dump()
    overrides = dict(overrides or {})
    init = overrides.get("J0_init")
    if "J0" not in overrides and isinstance(init, dict) and init.get("kind") == "explore":
        base.pop("J0")  # Ĵ(0) will be measured: the preset's own J0 does not apply
    base.update(overrides)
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
