"""``GET /link``, ``PUT /link``: delay settings (SIM_* parameters and planner bounds)."""

from __future__ import annotations

from fastapi import APIRouter

from api import schemas
from api.deps import JSON_ONLY, Reader, ServiceDep, Writer

router = APIRouter(prefix="/link", tags=["link"])


@router.get("", dependencies=[Reader])
async def get_link(service: ServiceDep) -> schemas.LinkPublic:
    """Configured delays, per-sysid values, what each vehicle took last, planner bounds."""
    return await service.call(service.link_public)  # settings change on the link loop


@router.put("", dependencies=[Writer], responses=JSON_ONLY)
async def put_link(body: schemas.LinkUpdate, service: ServiceDep) -> schemas.LinkPublic:
    """Set delays; simulated vehicles get PARAM_SET of their SIM_* parameters, read back.

    For every vehicle the values are also the planner's delay bounds of the
    next mission (uplink + jitter, downlink + jitter).
    """
    return await service.update_link(body)
