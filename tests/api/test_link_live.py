"""``PUT /link`` during a mission changes that mission's planning floors (issue 9).

The service's :meth:`api.service.GcsService.update_link` hands the new planner
bounds (delay + jitter) to every flying :class:`gcs.live.runner.MissionRunner`; a
mission started with explicit bounds keeps them as a lower limit. The runners
here are real but not flying (no vehicle is needed to check the hand-over; the
flight itself is ``tests/gcs/live/test_runner_multi.py``, acceptance 2).
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest

from api import schemas
from api.service import GcsService, _ActiveMission
from api.settings import Settings
from api.store import MissionStore
from gcs.live.config import RunnerConfig
from gcs.live.runner import MissionRunner


def _service(tmp_path: Path) -> GcsService:
    settings = Settings(listen="udpin:127.0.0.1:0", host="127.0.0.1", port=0, data_dir=tmp_path)
    return GcsService(settings, MissionStore(tmp_path / "m.sqlite3"), clock=time.time)


def _fly(service: GcsService, mission_id: str, req: schemas.MissionCreate) -> MissionRunner:
    runner = MissionRunner(
        RunnerConfig(
            controlled_sysid=req.controlled_sysid,
            intruder_sysids=tuple(req.intruder_sysids),
            uplink_ms=100.0,
            downlink_ms=100.0,
        )
    )
    service.active[mission_id] = _ActiveMission(
        id=mission_id, request=req, runner=runner, log_dir=Path("unused")
    )
    return runner


@pytest.mark.parametrize(
    ("update", "explicit_dn_ms", "want"),
    [
        ({"downlink_ms": 400.0}, None, (0.0, 400.0)),
        ({"downlink_ms": 400.0, "jitter_ms": 20.0}, None, (20.0, 420.0)),
        ({"uplink_ms": 150.0}, None, (150.0, 0.0)),
        ({"downlink_ms": 400.0}, 500.0, (0.0, 500.0)),  # the mission's own bound is a floor
    ],
)
def test_put_link_updates_the_running_missions_floors(
    tmp_path: Path,
    update: dict[str, float],
    explicit_dn_ms: float | None,
    want: tuple[float, float],
) -> None:
    service = _service(tmp_path)
    req = schemas.MissionCreate(
        kind="avoidance", controlled_sysid=1, intruder_sysids=[2], downlink_ms=explicit_dn_ms
    )
    runner = _fly(service, "m1", req)
    other = _fly(
        service,
        "m2",
        schemas.MissionCreate(kind="avoidance", controlled_sysid=5, intruder_sysids=[6]),
    )
    assert runner.delay_floors_ms == (100.0, 100.0)
    public = asyncio.run(service.update_link(schemas.LinkUpdate.model_validate(update)))
    assert runner.delay_floors_ms == pytest.approx(want)
    assert other.delay_floors_ms[1] == pytest.approx(
        want[1]
        if explicit_dn_ms is None
        else update.get("downlink_ms", 0.0) + update.get("jitter_ms", 0.0)
    )
    assert public.applied == []  # no vehicle heard: nothing to PARAM_SET


def test_per_sysid_downlink_of_an_intruder_raises_the_floor(tmp_path: Path) -> None:
    service = _service(tmp_path)
    runner = _fly(
        service,
        "m1",
        schemas.MissionCreate(kind="avoidance", controlled_sysid=1, intruder_sysids=[2]),
    )
    update = schemas.LinkUpdate(per_sysid={2: schemas.LinkValues(downlink_ms=300.0)})
    asyncio.run(service.update_link(update))
    assert runner.delay_floors_ms == pytest.approx((0.0, 300.0))
