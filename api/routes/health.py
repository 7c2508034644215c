"""``GET /health``."""

from __future__ import annotations

from fastapi import APIRouter

from api import schemas
from api.deps import Reader, ServiceDep
from api.service import VERSION

router = APIRouter(tags=["health"])


@router.get("/health", dependencies=[Reader])
async def health(service: ServiceDep) -> schemas.HealthPublic:
    """Status, version, uptime and the MAVLink link the GCS listens on."""
    listen, sysids = await service.call(
        lambda: (service.listen_addresses(), service.tracker.sysids())
    )  # links and tracker live on the link loop
    return schemas.HealthPublic(
        status="ok",
        version=VERSION,
        uptime_s=service.clock() - service.started_unix,
        listen=listen,
        vehicles=len(sysids),
        auth=service.settings.api_token is not None,
    )
