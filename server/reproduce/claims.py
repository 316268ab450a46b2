"""The paper's claims as measured numbers with thresholds and PASS/FAIL verdicts.

The claims: docs/METHOD.md §The experiment.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from server.reproduce.metrics import MIDDLE_HALF_WIDTH, NEAR_LIMIT_DEG

ACTIVE = ("s2", "w1")
"""The two joints of the experiment: S2 (joint 2) and W1 (joint 6)."""

RANGED = "w1"
"""The joint with a range (47–53°)."""

MIN_REGIME_MOTION_DEG = 0.5
"""A CASE 3 regime needs at least this much motion (Σ|u| [deg]) to be judged."""


@dataclass(frozen=True)
class Claim:
    """One claim and its verdict.

    Attributes:
        id: short identifier.
        source: where the claim comes from (e.g. "docs/METHOD.md §The experiment, CASE 1").
        statement: the claim in words.
        measured: the measured number(s), formatted with units.
        threshold: the pass condition, formatted with units.
        passed: the verdict.
        value: the number compared with the threshold (None when not measurable).
        details: supporting data (JSON-able).
    """

    id: str
    source: str
    statement: str
    measured: str
    threshold: str
    passed: bool
    value: float | None
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        """The verdict as text: PASS or FAIL."""
        return "PASS" if self.passed else "FAIL"


RunMetrics = Mapping[str, Any]
"""The :func:`server.reproduce.metrics.run_metrics` of one run, plus ``case``, ``J0``,
``status``, ``reason``."""


def _num(x: Any) -> float | None:
    if isinstance(x, int | float) and math.isfinite(float(x)):
        return float(x)
    return None


def _ok(value: float | None, test: Callable[[float], bool]) -> bool:
    return value is not None and test(value)


def _share(m: RunMetrics, joint: str) -> float | None:
    return _num((m.get("share") or {}).get(joint))


def _j0(m: RunMetrics) -> str:
    a, b = m["J0"]
    return f"[{a:g}, {b:g}]"


def _case_runs(runs: Mapping[str, RunMetrics], case: str) -> dict[str, RunMetrics]:
    return {k: m for k, m in runs.items() if m["case"] == case}


def _max(values: list[float | None]) -> float | None:
    """Largest value, or None when the list is empty or any value is missing."""
    if not values or any(v is None for v in values):
        return None
    return max(v for v in values if v is not None)


def _min(values: list[float | None]) -> float | None:
    """Smallest value, or None when the list is empty or any value is missing."""
    if not values or any(v is None for v in values):
        return None
    return min(v for v in values if v is not None)


def _spread(values: list[float | None]) -> float | None:
    if not values or any(v is None for v in values):
        return None
    nums = [v for v in values if v is not None]
    return max(nums) - min(nums)


def _share_list(runs: Mapping[str, RunMetrics], joint: str) -> str:
    parts = []
    for m in runs.values():
        s = _share(m, joint)
        parts.append(f"{_j0(m)}: {s:.2f}" if s is not None else f"{_j0(m)}: n/a")
    return "; ".join(parts)


def _range(m: RunMetrics) -> dict[str, Any]:
    return dict((m.get("ranges") or {}).get(RANGED) or {})


def _schedule_claim(case2: RunMetrics) -> Claim:
    r = _range(case2)
    span = _num(r.get("span_deg"))
    lo, hi = r.get("range_deg", [math.nan, math.nan])
    width = hi - lo
    return Claim(
        "schedule_demand",
        "docs/METHOD.md §Target schedule",
        "The target schedule demands more wrist motion than W1's range allows "
        "(measured where W1 does the whole task: CASE 2, paper Ĵ(0))",
        f"W1 span {span:.1f}° vs range width {width:g}°" if span is not None else "n/a",
        f"span ≥ 2 × {width:g}° = {2 * width:g}°",
        _ok(span, lambda v: v >= 2 * width),
        span,
        {"span_deg": span, "range_deg": [lo, hi]},
    )


def _case1_claims(case1: Mapping[str, RunMetrics], paper: RunMetrics) -> list[Claim]:
    s2 = _share(paper, "s2")
    shares = [_share(m, "s2") for m in case1.values()]
    spread = _spread(shares)
    angles = [_num(m["jacobian"].get("angle_jhat_J0_deg")) for m in case1.values()]
    worst = _max(angles)
    to_true = {_j0(m): _num(m["jacobian"].get("angle_jhat_jtrue_deg")) for m in case1.values()}
    return [
        Claim(
            "case1_s2",
            "docs/METHOD.md §The experiment, CASE 1",
            "Φ = Φ1: the task goes mainly to joint 2 (S2), from the paper's Ĵ(0) = [−10, −1]",
            f"S2 share {s2:.3f}" if s2 is not None else "n/a",
            "S2 share ≥ 0.70",
            _ok(s2, lambda v: v >= 0.70),
            s2,
        ),
        Claim(
            "case1_spread",
            "docs/METHOD.md §The experiment, CASE 1",
            "Φ = Φ1: how the task is shared changes a lot with Ĵ(0)",
            f"S2 share {_share_list(case1, 's2')} → spread "
            + (f"{spread:.3f}" if spread is not None else "n/a"),
            "spread (max − min of S2 share) ≥ 0.50",
            _ok(spread, lambda v: v >= 0.50),
            spread,
            {"s2_share": {_j0(m): _share(m, "s2") for m in case1.values()}},
        ),
        Claim(
            "case1_direction",
            "docs/METHOD.md §Direction of Ĵ",
            "Φ = Φ1, W = I: Ĵ keeps the direction of Ĵ(0), only its size adapts "
            "(so the sharing stays as Ĵ(0) set it, whatever the true J)",
            "largest angle(Ĵ final, Ĵ(0)) "
            + (f"{worst:.4f}°" if worst is not None else "n/a")
            + "; angle(Ĵ final, J true) "
            + ", ".join(f"{k}: {v:.1f}°" for k, v in to_true.items() if v is not None),
            "angle(Ĵ final, Ĵ(0)) ≤ 1° for every Ĵ(0)",
            _ok(worst, lambda v: v <= 1.0),
            worst,
            {"angle_jhat_jtrue_deg": to_true},
        ),
    ]


def _case2_claims(case2: Mapping[str, RunMetrics]) -> list[Claim]:
    shares = [_share(m, "w1") for m in case2.values()]
    worst = _min(shares)
    spread = _spread(shares)
    return [
        Claim(
            "case2_w1",
            "docs/METHOD.md §The experiment, CASE 2",
            "Φ = Φ3: the task goes mainly to joint 6 (W1), whatever Ĵ(0)",
            f"W1 share {_share_list(case2, 'w1')}",
            "W1 share ≥ 0.90 for every Ĵ(0)",
            _ok(worst, lambda v: v >= 0.90),
            worst,
        ),
        Claim(
            "case2_spread",
            "docs/METHOD.md §The experiment, CASE 2",
            "Φ = Φ3: the sharing does not depend on Ĵ(0)",
            "spread of W1 share " + (f"{spread:.4f}" if spread is not None else "n/a"),
            "spread ≤ 0.05",
            _ok(spread, lambda v: v <= 0.05),
            spread,
        ),
    ]


def _regime_claim(case3: RunMetrics, regime: str, joint: str, cid: str, text: str) -> Claim:
    reg = (_range(case3).get("regimes") or {}).get(regime) or {}
    share = _num((reg.get("share") or {}).get(joint))
    motion = sum((reg.get("motion_deg") or {}).values())
    enough = motion >= MIN_REGIME_MOTION_DEG
    other = next(j for j in ACTIVE if j != joint)
    oshare = _num((reg.get("share") or {}).get(other))
    measured = (
        f"{joint.upper()} share {share:.3f}, {other.upper()} {oshare:.3f} "
        f"(of {motion:.1f}° moved in {reg.get('n_samples', 0)} samples)"
        if share is not None and oshare is not None
        else f"n/a ({motion:.2f}° moved)"
    )
    return Claim(
        cid,
        "docs/METHOD.md §The experiment, CASE 3",
        text,
        measured,
        f"{joint.upper()} share ≥ 0.75 (and ≥ {MIN_REGIME_MOTION_DEG:g}° moved in the regime)",
        enough and _ok(share, lambda v: v >= 0.75),
        share,
        {"regime": dict(reg)},
    )


def _case3_claims(case3: RunMetrics, case2: RunMetrics) -> list[Claim]:
    r = _range(case3)
    exc = _num(r.get("max_excursion_deg"))
    lo, hi = r.get("range_deg", [math.nan, math.nan])
    within = r.get("time_within", {})
    exc2 = _num(_range(case2).get("max_excursion_deg"))
    mid, half = 0.5 * (lo + hi), MIDDLE_HALF_WIDTH * (hi - lo)
    interval = (
        f"W1 reached {r['min_reached_deg']:.2f}°–{r['max_reached_deg']:.2f}° "
        f"(range {lo:g}–{hi:g}°), largest excursion {exc:.2f}°; time within the range "
        f"{100 * within.get('0', math.nan):.0f} %, within ±0.5° "
        f"{100 * within.get('0.5', math.nan):.0f} %, within ±1° "
        f"{100 * within.get('1', math.nan):.0f} %"
        if exc is not None
        else "n/a"
    )
    return [
        _regime_claim(
            case3,
            "middle",
            "w1",
            "case3_middle",
            f"Φ = 2e-5 Φ2 + Φ3: near the middle of its range (central half, "
            f"{mid - half:g}–{mid + half:g}°) joint 6 (W1) takes the task",
        ),
        _regime_claim(
            case3,
            "near_limit_toward",
            "s2",
            "case3_limit",
            f"Φ = 2e-5 Φ2 + Φ3: near a limit of W1 (within {NEAR_LIMIT_DEG:g}° or beyond it), "
            "with the task pushing W1 further toward it, joint 2 (S2) takes the task",
        ),
        Claim(
            "case3_range",
            "docs/METHOD.md §The experiment (CASE 3) and §Joint limits",
            f"Φ = 2e-5 Φ2 + Φ3: W1 stays inside its range {lo:g}–{hi:g}°, up to the small "
            "crossing a discrete step can make before Φ2 bites",
            interval,
            "largest excursion beyond the range ≤ 0.5°",
            _ok(exc, lambda v: v <= 0.5),
            exc,
            {"w1": r},
        ),
        Claim(
            "case3_phi2_needed",
            "docs/METHOD.md §The experiment, CASE 3 (control)",
            "It is Φ2 that keeps W1 in range: without it (CASE 2, same schedule) W1 leaves it",
            f"CASE 2 largest excursion {exc2:.2f}°" if exc2 is not None else "n/a",
            "CASE 2 excursion ≥ 3°",
            _ok(exc2, lambda v: v >= 3.0),
            exc2,
        ),
    ]


def _all_runs_claims(runs: Mapping[str, RunMetrics]) -> list[Claim]:
    failed = {k: m.get("reason") for k, m in runs.items() if m.get("status") != "finished"}
    errors = {k: _num(m.get("final_error_px")) for k, m in runs.items()}
    worst_e = _max(list(errors.values()))
    preds = {k: _num(m.get("jacobian", {}).get("prediction_error")) for k, m in runs.items()}
    worst_p = _max(list(preds.values()))
    return [
        Claim(
            "runs_finished",
            "all runs",
            "Every run finishes: no tracker loss, no numerical failure",
            f"{len(runs) - len(failed)} of {len(runs)} finished",
            "all finished",
            not failed,
            float(len(failed)),
            {"failed": failed},
        ),
        Claim(
            "final_error",
            "docs/METHOD.md §The problem (tracking task)",
            "The image feature reaches its final target in every run",
            "final |e| "
            + ", ".join(f"{k}: {v:.3f} px" for k, v in errors.items() if v is not None),
            "final |e| ≤ 1 px in every run",
            _ok(worst_e, lambda v: v <= 1.0),
            worst_e,
        ),
        Claim(
            "jacobian_explains",
            "docs/METHOD.md §Jacobian estimation, eq. (4)",
            "Ĵ explains the motion (eq. 4): once learnt (final leg of the schedule), Ĵ(k) "
            "predicts the image motion of its own commands u(k) (the true J as reference)",
            "‖(Ĵ − J)u‖ / ‖J u‖ "
            + ", ".join(f"{k}: {v:.3f}" for k, v in preds.items() if v is not None),
            "≤ 0.15 in every run",
            _ok(worst_p, lambda v: v <= 0.15),
            worst_p,
        ),
    ]


def evaluate(runs: Mapping[str, RunMetrics]) -> list[Claim]:
    """All claims, from the metrics of every run keyed by run key.

    Needs the runs ``case1``, ``case2``, ``case3`` (paper Ĵ(0)) and the CASE 1 / CASE 2
    runs from other Ĵ(0) (any key, ``case`` field set).
    """
    case1, case2 = _case_runs(runs, "case1"), _case_runs(runs, "case2")
    return [
        _schedule_claim(runs["case2"]),
        *_case1_claims(case1, runs["case1"]),
        *_case2_claims(case2),
        *_case3_claims(runs["case3"], runs["case2"]),
        *_all_runs_claims(runs),
    ]
