"""``/missions``: start, list, get, stop, predictions, live events, logs."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fastapi import APIRouter, status
from fastapi.responses import FileResponse, Response, StreamingResponse
from fastapi.types import DecoratedCallable

from api import schemas
from api.deps import JSON_ONLY, Reader, ServiceDep, Writer
from api.service import GcsService, ServiceError

router = APIRouter(prefix="/missions", tags=["missions"])
_404: dict[int | str, dict[str, Any]] = {
    404: {"model": schemas.ErrorPublic, "description": "unknown mission"}
}
_409: dict[int | str, dict[str, Any]] = {
    409: {
        "model": schemas.ErrorPublic,
        "description": "conflict (vehicle busy or unseen, mission not flying)",
    }
}


@router.post(
    "",
    dependencies=[Writer],
    status_code=status.HTTP_201_CREATED,
    responses={
        **_409,
        **JSON_ONLY,
        429: {"model": schemas.ErrorPublic, "description": "too many missions flying at once"},
    },
)
async def create_mission(body: schemas.MissionCreate, service: ServiceDep) -> schemas.MissionPublic:
    """Start a mission (one flying mission per controlled vehicle, at most ``max_missions``
    at once)."""
    rec = await service.start_mission(body)
    return service.public(rec)


@router.get("", dependencies=[Reader])
def list_missions(service: ServiceDep) -> list[schemas.MissionPublic]:
    """Every mission, oldest first, with live metrics for the flying ones."""
    return [service.public(r) for r in service.store.list()]


@router.get("/{mission_id}", dependencies=[Reader], responses=_404)
def get_mission(mission_id: str, service: ServiceDep) -> schemas.MissionPublic:
    """Status, reason, times and metrics of one mission."""
    return service.public(service.get(mission_id))


@router.post("/{mission_id}/stop", dependencies=[Writer], responses={**_404, **_409, **JSON_ONLY})
async def stop_mission(mission_id: str, service: ServiceDep) -> schemas.MissionPublic:
    """Stop a flying mission: the vehicle holds its position; status ``stopped``."""
    return service.public(await service.stop_mission(mission_id))


@router.get(
    "/{mission_id}/predictions",
    dependencies=[Reader],
    responses=_404,
    response_model=schemas.PredictionsPublic,
)
async def predictions(mission_id: str, service: ServiceDep) -> Response:
    """The newest step: predicted intruder ellipsoids per horizon step, half-spaces, plan."""
    # encoded once per control step (GcsService.predictions_json), on this loop, not the
    # link loop; async: no thread-pool hop
    return Response(service.predictions_json(mission_id), media_type="application/json")


@router.get(
    "/{mission_id}/events",
    dependencies=[Reader],
    response_class=StreamingResponse,
    responses={**_404, 200: {"content": {"text/event-stream": {}}}},
)
async def events(mission_id: str, service: ServiceDep) -> StreamingResponse:
    """Server-Sent Events: ``snapshot`` (one per control step), ``spoof_suspected`` (before
    the snapshot of a step at which a vehicle's position reports were rejected as impossible:
    ``{"step", "t_unix", "sysids"}``), ``separation_violation`` (before the snapshot of a step
    whose measured separation to ``sysids`` is below the safety radius: ``{"step",
    "t_unix", "sysids", "separation_m"}``), ``heartbeat``, ``end`` (the mission, with its
    final status and metrics), ``progress`` (a line of the runner's: setup waits such as
    ``waiting for a position ... 20 s of 90``, holds, resumes: ``{"t_unix", "text"}``)."""
    service.get(mission_id)  # 404 before the stream starts

    async def stream() -> AsyncIterator[str | bytes]:
        yield "retry: 2000\n\n"
        async for item in service.events(mission_id):
            if item is None:
                end = service.public(service.get(mission_id)).model_dump_json()
                yield f"event: end\ndata: {end}\n\n"
                return
            if not item:
                yield "event: heartbeat\ndata: {}\n\n"
                continue
            if "progress" in item:
                yield f"event: progress\ndata: {json.dumps(item['progress'])}\n\n"
                continue
            if item.get("below_safety_radius"):
                violation = {
                    "step": item["step"],
                    "t_unix": item["t_unix"],
                    "sysids": item["below_safety_radius"],
                    "separation_m": item.get("separation_m"),
                }
                yield f"event: separation_violation\ndata: {json.dumps(violation)}\n\n"
            if item.get("spoof_suspected"):
                spoof = {
                    "step": item["step"],
                    "t_unix": item["t_unix"],
                    "sysids": item["spoof_suspected"],
                }
                yield f"event: spoof_suspected\ndata: {json.dumps(spoof)}\n\n"
            yield service.snapshot_event(mission_id, item)  # pre-encoded, once per step

    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(stream(), media_type="text/event-stream", headers=headers)


@dataclass(frozen=True)
class _LogFile:
    """A file of a mission's log folder, served at ``GET /missions/{mission_id}/<route>``."""

    route: str
    name: str
    media_type: str

    def get(self) -> Callable[[DecoratedCallable], DecoratedCallable]:
        """The router's decorator of this file's ``GET`` route."""
        return router.get(
            f"/{{mission_id}}/{self.route}",
            dependencies=[Reader],
            response_class=FileResponse,
            responses={**_404, 200: {"content": {self.media_type: {}}}},
        )

    def response(self, mission_id: str, service: GcsService) -> FileResponse:
        """The mission's file; ServiceError 404 if the mission or the file (yet) is not there."""
        path = Path(service.get(mission_id).log_dir) / self.name
        if not path.is_file():
            raise ServiceError(404, f"mission {mission_id} has no {self.name} (yet)")
        return FileResponse(path, media_type=self.media_type, filename=f"{mission_id}-{self.name}")


_STEP_LOG = _LogFile(route="log", name="steps.jsonl", media_type="application/x-ndjson")
_TLOG = _LogFile(route="tlog", name="mission.tlog", media_type="application/octet-stream")


@_STEP_LOG.get()
def step_log(mission_id: str, service: ServiceDep) -> FileResponse:
    """The JSON Lines step log (one object per control step)."""
    return _STEP_LOG.response(mission_id, service)


@_TLOG.get()
def tlog(mission_id: str, service: ServiceDep) -> FileResponse:
    """The MAVLink telemetry log of the mission (readable by pymavlink/MAVProxy tools)."""
    return _TLOG.response(mission_id, service)
