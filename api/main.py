"""The FastAPI app factory: :func:`create_app` (settings in, app out; nothing at import time)."""

from __future__ import annotations

import logging
import math
import sqlite3
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from api.guards import RequestGuards
from api.links import FD_EXHAUSTED, FD_EXHAUSTED_MESSAGE
from api.routes import health, link, missions, vehicles, viewer
from api.schemas import ErrorPublic
from api.service import VERSION, GcsService, ServiceError
from api.settings import Settings, load_settings
from api.store import MissionStore

logger = logging.getLogger(__name__)

HOST_ERROR: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorPublic, "description": "Host header not served (api.guards)"},
}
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
    limit_resource_logs()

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

    @app.exception_handler(OSError)
    async def _os_error(_request: Request, exc: OSError) -> JSONResponse:
        # the machine, not the request: out of file descriptors, a full disk ... (503)
        logger.warning("request failed on the server's resources: %r", exc)
        detail = (
            FD_EXHAUSTED_MESSAGE
            if exc.errno in FD_EXHAUSTED
            else "server resources exhausted: try again later"
        )
        return JSONResponse(status_code=503, content={"detail": detail})

    @app.exception_handler(sqlite3.OperationalError)
    async def _store_error(_request: Request, exc: sqlite3.OperationalError) -> JSONResponse:
        logger.warning("mission store unavailable: %s", exc)
        return JSONResponse(
            status_code=503, content={"detail": "mission store unavailable: try again later"}
        )

    app.add_middleware(RequestGuards, hosts=cfg.accepted_hosts())
    for module in (health, vehicles, link, missions):
        app.include_router(module.router, responses={**AUTH_ERRORS, **HOST_ERROR})
    app.include_router(viewer.router)
    app.mount("/static", StaticFiles(directory=viewer.STATIC_DIR), name="static")
    return app


class _OncePer(logging.Filter):
    """Pass a record whose message contains ``text`` at most once per ``period_s`` (with the
    count held back since), every other record as it is.

    asyncio logs "socket.accept() out of system resource" with a traceback for every
    connection the listening socket cannot accept while the process is out of file
    descriptors: in one measured run 220 921 lines in a few seconds, a flood that fills the
    log (and blocks the server on a pipe nobody reads)."""

    def __init__(self, text: str, period_s: float) -> None:
        super().__init__()
        self.text, self.period_s = text, period_s
        self._last = -math.inf
        self.held_back = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if self.text not in record.getMessage():
            return True
        now = time.monotonic()
        if now - self._last < self.period_s:
            self.held_back += 1
            return False
        self._last = now
        if self.held_back:
            record.msg = f"{record.msg} ({self.held_back} such messages held back)"
            self.held_back = 0
        record.exc_info = None  # the traceback says nothing the message does not
        return True


def limit_resource_logs() -> None:
    """Install :class:`_OncePer` on the ``asyncio`` logger for what it logs while the process
    is out of file descriptors (once per process)."""
    log = logging.getLogger("asyncio")
    if not any(isinstance(f, _OncePer) for f in log.filters):
        log.addFilter(_OncePer("out of system resource", period_s=10.0))
        # each of those failed accepts has scheduled a retry: after the server closed its
        # socket, every one of them fails again, logged as an exception in _start_serving
        log.addFilter(_OncePer("_start_serving", period_s=10.0))


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by its name (``"nan"``, ``"inf"``)."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
