"""FastAPI dependencies: settings, the service, the bearer-token guards (``Annotated`` aliases).

They are ``async``: FastAPI runs a plain ``def`` dependency in its thread pool, and on
every request such hops hand the GIL back and forth with the link thread the control
loop runs on; these do no I/O, so they run inline.
"""

from __future__ import annotations

import secrets
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from api.schemas import ErrorPublic
from api.service import GcsService
from api.settings import Settings

_bearer = HTTPBearer(auto_error=False, description="DELAYGCS_API_TOKEN, if the service has one")


async def get_settings(request: Request) -> Settings:
    """The settings the app was created with (override in tests with ``dependency_overrides``)."""
    settings: Settings = request.app.state.settings
    return settings


async def get_service(request: Request) -> GcsService:
    """The running GCS service of this app."""
    service: GcsService = request.app.state.service
    return service


SettingsDep = Annotated[Settings, Depends(get_settings)]
ServiceDep = Annotated[GcsService, Depends(get_service)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


def _check(settings: Settings, creds: HTTPAuthorizationCredentials | None) -> None:
    if settings.api_token is None:
        return
    if creds is None:
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail="this route needs 'Authorization: Bearer <token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not secrets.compare_digest(creds.credentials.encode(), settings.api_token.encode()):
        raise HTTPException(status_code=status.HTTP_403_FORBIDDEN, detail="wrong token")


async def require_token(settings: SettingsDep, creds: Credentials) -> None:
    """Mutating routes: the bearer token, when one is configured (401 missing, 403 wrong)."""
    _check(settings, creds)


async def require_read(settings: SettingsDep, creds: Credentials) -> None:
    """Reading routes: the token, when one is configured, unless ``public_reads``."""
    if not settings.public_reads:
        _check(settings, creds)


Writer = Depends(require_token)
JSON_ONLY: dict[int | str, dict[str, Any]] = {
    415: {"model": ErrorPublic, "description": "not Content-Type: application/json (api.guards)"}
}
"""The status a state-changing route's guard answers (:class:`api.guards.RequestGuards`)."""
Reader = Depends(require_read)
