"""Waiting for the autopilot through the API (issue 20 point 2): a vehicle whose EKF never
gets a position is waited for ``position_wait_s``, the mission says so while it waits
(its ``reason``, ``metrics.progress``, SSE ``progress`` events), and ends ``failed``
naming what never came. The vehicles (controlled 1, intruder 2) are
:class:`tests.helpers.fake_autopilot.FakeAutopilot` without positions; the server is a real
uvicorn on 127.0.0.1."""

from __future__ import annotations

from collections.abc import Callable

from bench.stack import post_mission, wait_until
from tests.api.conftest import LiveServer
from tests.conftest import free_udp_port
from tests.helpers.fake_autopilot import FakeAutopilot
from tests.helpers.sse import mission_events


def test_a_vehicle_without_a_position_is_waited_for_with_progress(
    live_server: Callable[..., LiveServer],
) -> None:
    udp = free_udp_port()
    srv = live_server(listen=f"udpin:127.0.0.1:{udp}")
    with (
        FakeAutopilot(udp, positions=False),
        FakeAutopilot(udp, sysid=2, positions=False),
        srv.client() as c,
    ):
        wait_until(lambda: len(c.get("/vehicles").json()) == 2, 10, "both on /vehicles")
        r = post_mission(c, "avoidance", position_wait_s=11, timeout_s=30)
        assert r.status_code == 201, r.text
        mid = r.json()["id"]
        waiting = wait_until(
            lambda: (
                "waiting for a position" in (m := c.get(f"/missions/{mid}").json())["reason"] and m
            ),
            10,
            "the waiting line as the mission's reason",
        )
        assert waiting["status"] == "pending"
        events = mission_events(c, mid, 30)
        mission = c.get(f"/missions/{mid}").json()
    assert mission["status"] == "failed", mission
    assert "timed out waiting for LOCAL_POSITION_NED of the controlled vehicle" in mission["reason"]
    assert "no EKF position" in mission["reason"]
    texts = [p["text"] for p in mission["metrics"]["progress"]]
    assert any(
        "waiting for a position of the controlled vehicle" in t and t.endswith("of 11")
        for t in texts
    )
    assert all(k in ("progress", "heartbeat", "end") for k, _ in events)
    assert [d["text"] for k, d in events if k == "progress"][:1] == [texts[-1]]  # the 10 s line
