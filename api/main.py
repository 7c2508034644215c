"""The FastAPI app factory: :func:`create_app` (settings in, app out; nothing at import time)."""

from __future__ import annotations

import logging
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from api.routes import health, link, missions, vehicles, viewer
from api.schemas import ErrorPublic
from api.service import VERSION, GcsService, ServiceError
from api.settings import Settings, load_settings
from api.store import MissionStore

logger = logging.getLogger(__name__)

AUTH_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorPublic, "description": "token required (DELAYGCS_API_TOKEN is set)"},
    403: {"model": ErrorPublic, "description": "wrong token"},
}


def create_app(settings: Settings | None = None, *, defer_abort: bool = False) -> FastAPI:
    """The app: the GCS service (link, tracker, missions) starts and stops with it.

    Parameters
    ----------
    settings : Settings, optional
        Default: :func:`api.settings.load_settings` (the ``DELAYGCS_*`` environment).
    defer_abort : bool
        Leave the missions a previous process left flying alone at start-up (the caller
        marks them ``aborted`` once it owns the data dir and has bound its ports:
        ``delaygcs serve``, :mod:`gcs.cli.serve`); default: mark them at start-up.
    """
    cfg = settings if settings is not None else load_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = MissionStore(cfg.database, abort_running=not defer_abort)
        if store.aborted_on_open:
            logger.warning("%d mission(s) marked aborted after a restart", store.aborted_on_open)
        service = GcsService(cfg, store)
        await service.start()
        app.state.service = service
        try:
            yield
        finally:
            await service.close()
            store.close()

    app = FastAPI(
        title="delaygcs",
        version=VERSION,
        description="Ground station that keeps a teleoperated drone safe under link delay: "
        "reachable-set prediction of an intruder and MPC avoidance over MAVLink.",
        lifespan=lifespan,
    )
    app.state.settings = cfg

    @app.exception_handler(ServiceError)
    async def _service_error(_request: Request, exc: ServiceError) -> JSONResponse:
        if exc.status_code == 422:  # the same shape as FastAPI's own validation errors
            detail = [{"type": "value_error", "loc": list(exc.loc), "msg": exc.message}]
            return JSONResponse(status_code=422, content={"detail": detail})
        return JSONResponse(status_code=exc.status_code, content={"detail": exc.message})

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own handler echoes the input, and JSON has no NaN or Infinity: a body
        # with NaN, Infinity or 1e400 would make the 422 itself fail (a 500)
        return JSONResponse(
            status_code=422, content={"detail": _finite(jsonable_encoder(exc.errors()))}
        )

    for module in (health, vehicles, link, missions):
        app.include_router(module.router, responses=AUTH_ERRORS)
    app.include_router(viewer.router)
    app.mount("/static", StaticFiles(directory=viewer.STATIC_DIR), name="static")
    return app


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by its name (``"nan"``, ``"inf"``)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
