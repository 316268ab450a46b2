"""``create_app(settings)``: the FastAPI app whose lifespan opens the store and runs the manager."""

from __future__ import annotations

import gc
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any, Protocol

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.concurrency import run_in_threadpool

from server.api.deps import require_read_token
from server.api.errors import install_error_handlers
from server.api.figure_service import FigureService
from server.api.guard import RequestGuard
from server.api.limits import BodySizeLimit
from server.api.routes import configs, figures, health, methods, presets, runs, studies
from server.hosts import HostAllowList
from server.manager import RunManager
from server.settings import Settings
from server.store import RunStore
from server.studies.service import StudyService
from server.studies.spec import StudyLimits

__all__ = ["View", "ViewFactory", "create_app"]

log = logging.getLogger(__name__)


class View(Protocol):
    """What the live view (``server/view/``) hands back: something to close at shutdown."""

    def close(self) -> None:
        """Stop serving and release the view's threads and ports."""
        ...


ViewFactory = Callable[[RunManager, Settings], View]
"""``view_factory(manager, settings) -> View``: starts the live view against the manager."""


def create_app(
    settings: Settings | None = None, *, view_factory: ViewFactory | None = None
) -> FastAPI:
    """Build the app; nothing starts until its lifespan runs (uvicorn, ``with TestClient``).

    Lifespan: open the run store under ``settings.data_dir``, start the run
    manager (marking runs a crash left active ``interrupted``), start the
    view if a factory is given; at shutdown close the view, stop running runs
    (``stopped``) and close the store. State lives on ``app.state``:
    ``settings``, ``store``, ``manager``, ``studies``, ``view``.

    Args:
        settings: server settings (default: from the environment).
        view_factory: starts the viser live view; None for none.
    """
    settings = settings if settings is not None else Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        figure_service = FigureService(
            settings.max_figure_renders,
            int(settings.figure_cache_mb * 1e6),
            max_waiting=settings.max_figure_waiting,
        )
        # the process's caches of stored runs forget what the store forgets (a deleted or
        # ended run, a study's new status), from the store's opening on: it finishes the
        # deletes a crash interrupted before it returns
        store = RunStore(
            settings.db_path,
            reserve_bytes=int(settings.store_reserve_mb * 1e6),
            forget_hooks=(figure_service.forget, runs.forget_stored_models),
        )
        manager = RunManager(
            store,
            max_parallel=settings.max_parallel,
            max_queue=settings.max_queue,
            max_duration_s=settings.max_duration_s,
            max_samples=settings.max_samples,
            flush_every_s=settings.flush_every_s,
            image_every=settings.image_every,
        )
        manager.start()
        study_service = StudyService(
            store,
            manager,
            limits=StudyLimits(
                max_runs=settings.max_study_runs,
                max_duration_s=settings.max_duration_s,
                max_samples=settings.max_samples,
                max_study_samples=settings.max_study_samples,
            ),
            ray_address=settings.ray_address,
            ray_cpus=settings.ray_cpus,
            ray_object_store_mb=settings.ray_object_store_mb,
        )
        study_service.start()
        app.state.store = store
        app.state.manager = manager
        app.state.studies = study_service
        app.state.figures = figure_service
        app.state.view = None
        # --- live view hook: server/view/ plugs in through `view_factory` ---------------
        if view_factory is not None:
            try:
                app.state.view = view_factory(manager, settings)
            except Exception:  # the REST API stays useful without the view
                log.exception("the live view did not start; serving the REST API only")
        # what start-up made (imports, models, the view's scene) lives as long as the
        # process: out of the collector's reach, a full collection no longer walks it.
        # Once per process (a test process starts many apps: later ones freeze nothing)
        if gc.get_freeze_count() == 0:
            gc.freeze()
        try:
            yield
        finally:
            view = app.state.view
            app.state.view = None
            if view is not None:
                try:
                    view.close()
                except Exception:
                    log.exception("closing the live view failed")
            await run_in_threadpool(study_service.shutdown, settings.shutdown_timeout_s)
            await run_in_threadpool(manager.shutdown, settings.shutdown_timeout_s)
            await run_in_threadpool(app.state.figures.close)
            store.close()

    # /docs from bundled Swagger UI files (no CDN: works offline); no /redoc, whose page
    # loads a logo from the internet
    app = FastAPIOffline(
        title="pa10-servo",
        summary="Adaptive visual servoing (Ishida, Hosoda, Asada) on a simulated PA10",
        description="Start runs from the paper's presets or a full configuration, change gains "
        "while they run, stop them and download their samples. Angles are in degrees [deg], "
        "image features in pixels [px], times in seconds [s]; every field names its unit.",
        version="0.1.0",
        lifespan=lifespan,
        static_url="/docs/static",
        redoc_url=None,
        # no OpenTelemetry: FastAPI would otherwise look for configured providers on
        # every request (a tenth of a small request's time on the event loop)
        telemetry={"tracing": False, "metrics": False, "logs": False},
    )
    app.state.settings = settings
    app.state.view = None
    install_error_handlers(app)
    reads = [Depends(require_read_token)]  # a no-op unless settings.read_token
    app.include_router(health.router, prefix="/api")
    for router in (presets.router, configs.router, methods.router, runs.router, studies.router):
        app.include_router(router, prefix="/api", dependencies=reads)
    app.include_router(figures.router, dependencies=reads)  # its paths start with /api
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_request_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "PATCH", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    # outermost: a foreign Host (DNS rebinding) or ambiguous framing never reaches the app
    hosts = HostAllowList(settings.host, settings.allowed_hosts)
    app.add_middleware(RequestGuard, hosts=hosts, origins=settings.cors_origins)
    if settings.token is None:
        _document_no_auth(app)
    if settings.web_dir is not None and settings.web_dir.is_dir():
        # after the /api routes, so that they win
        app.mount("/", StaticFiles(directory=settings.web_dir, html=True), name="web")
    return app


def _document_no_auth(app: FastAPI) -> None:
    """Without a token no endpoint needs auth: drop the Bearer scheme from the OpenAPI schema."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = build()
            for operations in doc.get("paths", {}).values():
                for operation in operations.values():
                    operation.pop("security", None)
            doc.get("components", {}).pop("securitySchemes", None)
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
