"""``GET /vehicles`` (what the tracker knows), ``POST /vehicles`` (connect, assign a role),
``DELETE /vehicles/{sysid}`` (forget one, close the links only it used)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, status

from api import schemas
from api.deps import JSON_ONLY, Reader, ServiceDep, Writer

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
        403: {"model": schemas.ErrorPublic, "description": "host not allowed (--allow-connect)"},
        409: {
            "model": schemas.ErrorPublic,
            "description": "already connected, too many links, or cannot connect",
        },
        503: {"model": schemas.ErrorPublic, "description": "out of file descriptors"},
        **JSON_ONLY,
    },
)
async def connect_vehicle(
    body: schemas.VehicleConnect, service: ServiceDep
) -> schemas.VehicleConnectPublic:
    """Connect to a vehicle at a pymavlink-style address and/or assign a role to a sysid.

    The address must resolve to loopback or to what the operator allows (``serve
    --allow-connect``); the link is opened to the resolved IP."""
    connected = None
    if body.address is not None:
        connected = await service.connect(body.address)
    if body.sysid is not None and body.role is not None:
        await service.call(service.roles.__setitem__, body.sysid, body.role)
    return schemas.VehicleConnectPublic(connected=connected, sysid=body.sysid, role=body.role)


@router.delete(
    "/{sysid}",
    dependencies=[Writer],
    responses={
        404: {"model": schemas.ErrorPublic, "description": "no such vehicle"},
        409: {"model": schemas.ErrorPublic, "description": "it flies in a mission"},
    },
)
async def remove_vehicle(
    sysid: Annotated[int, Path(ge=0, le=255)], service: ServiceDep
) -> schemas.VehicleRemovedPublic:
    """Forget a vehicle (until it is heard again) and close the links ``POST /vehicles``
    opened that no other vehicle is heard on; refused while a mission uses it."""
    return await service.remove_vehicle(sysid)
