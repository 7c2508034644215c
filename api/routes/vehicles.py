"""``GET /vehicles`` (what the tracker knows), ``POST /vehicles`` (connect, assign a role)."""

from __future__ import annotations

from fastapi import APIRouter, status

from api import schemas
from api.deps import Reader, ServiceDep, Writer

router = APIRouter(prefix="/vehicles", tags=["vehicles"])


@router.get("", dependencies=[Reader])
async def list_vehicles(service: ServiceDep) -> list[schemas.VehiclePublic]:
    """Every system seen: role, autopilot, mode, armed, position with its age, delays, loss,
    MAVLink signing (with a key, systems that cannot sign are never seen: only rejected)."""
    return await service.call(service.vehicles)  # the tracker lives on the link loop


@router.post(
    "",
    dependencies=[Writer],
    status_code=status.HTTP_201_CREATED,
    responses={
        409: {"model": schemas.ErrorPublic, "description": "already connected or cannot connect"}
    },
)
async def connect_vehicle(
    body: schemas.VehicleConnect, service: ServiceDep
) -> schemas.VehicleConnectPublic:
    """Connect to a vehicle at a pymavlink-style address and/or assign a role to a sysid."""
    connected = None
    if body.address is not None:
        connected = await service.connect(body.address)
    if body.sysid is not None and body.role is not None:
        await service.call(service.roles.__setitem__, body.sysid, body.role)
    return schemas.VehicleConnectPublic(connected=connected, sysid=body.sysid, role=body.role)
