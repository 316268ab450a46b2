"""GET /api/methods: the control methods a run can use (RunConfig ``method``)."""

from __future__ import annotations

from fastapi import APIRouter

from core import DEFAULT_METHOD, method_class, method_names
from server.api.schemas import MethodOut

router = APIRouter(prefix="/methods", tags=["methods"])


@router.get("", response_model=list[MethodOut], summary="All control methods")
def list_methods() -> list[MethodOut]:
    """Every method, the paper's (the default) first; see docs/METHOD.md §Baselines."""
    out = []
    for name in method_names():
        cls = method_class(name)
        out.append(
            MethodOut(
                name=name,
                title=cls.title,
                reference=cls.reference,
                default=name == DEFAULT_METHOD,
                oracle=cls.oracle,
                uses_alpha=cls.uses_alpha,
                supports_strict_limits=cls.supports_strict_limits,
                settings=list(cls.settings),
            )
        )
    return out
