"""core.records.assemble: the per-cycle construction of a frozen record."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from core.records import Observation, StepRecord, assemble
from server.sim.types import Snapshot


def _step_record_values() -> dict[str, object]:
    a = np.arange(2.0)
    return {
        "k": 3,
        "x_px": a,
        "xd_px": a,
        "e_px": a,
        "jhat": a[None],
        "phi1": None,
        "phi2": None,
        "phi3": None,
        "phi": np.eye(2),
        "j_pinv": a[:, None],
        "u_deg": a,
        "limit_scale": 1.0,
        "clamped": (),
        "method": "adaptive_pinv",
        "oracle": False,
        "u_ff_deg": None,
        "u_null_deg": None,
    }


def test_assemble_makes_the_object_the_constructor_makes() -> None:
    values = _step_record_values()
    made, built = assemble(StepRecord, values), StepRecord(**values)  # type: ignore[arg-type]
    assert type(made) is StepRecord
    assert dataclasses.asdict(made).keys() == dataclasses.asdict(built).keys()
    for name in values:
        assert getattr(made, name) is getattr(built, name)
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.k = 4  # type: ignore[misc]
    again = pickle.loads(pickle.dumps(made))
    assert again.k == 3 and np.array_equal(again.u_deg, made.u_deg)


def test_assemble_needs_every_field_and_no_other() -> None:
    values = _step_record_values()
    del values["u_null_deg"]  # a field with a default is still required
    with pytest.raises(TypeError, match="u_null_deg"):
        assemble(StepRecord, values)
    with pytest.raises(TypeError, match="bogus"):
        assemble(Observation, {"bogus": 1})
    with pytest.raises(TypeError):
        assemble(Snapshot, {"k": 1})
