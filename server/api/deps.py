"""FastAPI dependencies: the manager, store and settings from ``app.state``; token; run ids.

They are ``async def``: each only reads ``app.state`` or compares a token, and FastAPI runs
a plain ``def`` dependency in its thread pool (one thread hand-off per dependency and
request, a large part of a small request's cost).
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.api.schemas import RUN_ID_PATTERN
from server.manager import RunManager
from server.settings import Settings
from server.store import RunStore

_bearer = HTTPBearer(
    auto_error=False,
    description="API token; required on mutating endpoints only when the server sets "
    "PA10_SERVO_TOKEN",
)


async def get_settings(request: Request) -> Settings:
    """The app's settings."""
    settings: Settings = request.app.state.settings
    return settings


async def get_manager(request: Request) -> RunManager:
    """The app's run manager (started by the lifespan)."""
    manager: RunManager = request.app.state.manager
    return manager


async def get_store(request: Request) -> RunStore:
    """The app's run store (opened by the lifespan)."""
    store: RunStore = request.app.state.store
    return store


SettingsDep = Annotated[Settings, Depends(get_settings)]
ManagerDep = Annotated[RunManager, Depends(get_manager)]
StoreDep = Annotated[RunStore, Depends(get_store)]
RunId = Annotated[
    str,
    Path(
        pattern=RUN_ID_PATTERN,
        description="Run id: 32 lowercase hex digits, as returned by POST /api/runs",
    ),
]


async def require_token(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Refuse a mutating request without the server's token (if it has one) with 401."""
    if settings.token is None:
        return
    expected = settings.token.get_secret_value().encode()
    given = credentials.credentials.encode() if credentials is not None else b""
    if credentials is None or not hmac.compare_digest(given, expected):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="missing or wrong API token: send 'Authorization: Bearer <token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )


async def require_read_token(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """With ``settings.read_token``, refuse reads without the token too (401)."""
    if settings.read_token:
        await require_token(settings, credentials)


Mutating = [Depends(require_token)]
"""Dependencies of every endpoint that changes state."""
