"""The service's link loop: links, tracker and missions on their own thread (issue 8).

A started :class:`api.service.GcsService` runs its coroutines on its
:class:`api.service.LinkLoop`; event-stream subscribers live on the caller's loop
and get the link loop's step records (and the end) through that loop.
"""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path
from typing import Any

from api import schemas
from api.service import GcsService, _ActiveMission, _publish
from api.settings import Settings
from api.store import MissionRecord, MissionStore
from gcs.live.config import RunnerConfig
from gcs.live.runner import MissionRunner


def _mission(store: MissionStore, tmp_path: Path) -> _ActiveMission:
    req = schemas.MissionCreate(kind="tracking", controlled_sysid=1, intruder_sysids=[2])
    store.add(
        MissionRecord(
            id="m1",
            seq=1,
            kind="tracking",
            status="running",
            reason=None,
            controlled_sysid=1,
            intruder_sysids=[2],
            created_unix=0.0,
            started_unix=0.0,
            ended_unix=None,
            uplink_ms=0.0,
            downlink_ms=0.0,
            request=req.model_dump(mode="json"),
        )
    )
    runner = MissionRunner(RunnerConfig(controlled_sysid=1, intruder_sysids=(2,)))
    return _ActiveMission(id="m1", request=req, runner=runner, log_dir=tmp_path)


def test_subscribers_on_the_http_loop_get_the_link_loops_records_and_the_end(
    tmp_path: Path,
) -> None:
    settings = Settings(
        listen="udpin:127.0.0.1:0",
        host="127.0.0.1",
        port=0,
        data_dir=tmp_path,
        event_heartbeat_s=30.0,
    )
    store = MissionStore(tmp_path / "m.sqlite3")
    service = GcsService(settings, store)

    async def main() -> None:
        await service.start()
        try:
            link_thread = await service.call(threading.get_ident)
            assert link_thread != threading.get_ident()
            assert service.listen_addresses()[0] != "udpin:127.0.0.1:0"  # bound there
            run = _mission(store, tmp_path)
            run.latest = {"step": 0}
            service.active = {"m1": run}
            got: list[dict[str, Any] | None] = []
            first = asyncio.Event()

            async def read() -> None:
                async for item in service.events("m1"):
                    got.append(item)
                    first.set()

            reader = asyncio.create_task(read())
            await asyncio.wait_for(first.wait(), 5.0)  # subscribed: the newest step came
            recs = [{"step": k} for k in range(1, 4)]
            for rec in recs:
                await service.call(_publish, run, rec)
            await service.call(_publish, run, None)
            await asyncio.wait_for(reader, 5.0)
            assert got == [{"step": 0}, *recs, None]
            assert [item async for item in service.events("m1")] == [None]  # joined late
        finally:
            await service.close()

    asyncio.run(main())
    store.close()
