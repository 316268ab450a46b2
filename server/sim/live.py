"""The live-change rules: which RunConfig fields may change while a run runs; checking one."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from core import method_class
from server.sim.config import RunConfig, Target

__all__ = ["LIVE_FIELDS", "jsonable_change", "validate_live_change"]

LIVE_FIELDS: tuple[str, ...] = ("gain", "alpha", "target", "joint_ranges_deg", "strict_limits")
"""RunConfig fields that may change while a run is running (the one list: the API's
LiveParams, the manager, the run and the live view follow it)."""


def validate_live_change(config: RunConfig, changes: Mapping[str, Any]) -> RunConfig:
    """Return ``config`` with ``changes`` applied, validated as a whole.

    Raises:
        ValueError: a field that cannot change live (named; ``method`` is fixed for a
            run), α for a method without it, or an invalid value (pydantic's
            ValidationError names the field).
    """
    for key in changes:
        if key not in LIVE_FIELDS:
            raise ValueError(f"{key}: cannot be changed while a run is running")
    cls = method_class(config.method)
    if "alpha" in changes and not cls.uses_alpha:
        raise ValueError(f"alpha: the method {config.method!r} has no (α1, α2, α3)")
    data = config.model_dump()
    data.update(changes)
    new = RunConfig.model_validate(data)
    new.target.value_px(0.0, [0.0] * len(new.features))  # a schedule the loop can evaluate
    return new


def jsonable_change(changes: Mapping[str, Any]) -> dict[str, Any]:
    """A live change as JSON-like values (a Target as its dict), for its ``set`` event."""
    return {k: v.model_dump() if isinstance(v, Target) else v for k, v in changes.items()}
