"""Truthful outcomes through the API (issue 20 point 1): a mission that ended as planned
but measured an intruder inside the safety radius ends ``completed_with_violation``, with
the separation per intruder in its metrics and ``separation_violation`` events on its
stream. The intruder is :class:`tests.helpers.rammer.Rammer`, glued 0.3 m to the vehicle;
real ``delaygcs sim`` and ``delaygcs serve`` processes on 127.0.0.1.
"""

from __future__ import annotations

import socket
from pathlib import Path

from bench.stack import LOCALHOST, free_port, post_mission, vehicles_heard, wait_until
from gcs import thesis
from tests.api.conftest import Stack
from tests.conftest import _start_delaygcs, free_udp_port
from tests.helpers.rammer import Rammer
from tests.helpers.runs import sim_args
from tests.helpers.sse import mission_events


def test_a_mission_that_measured_a_violation_is_not_completed(tmp_path: Path) -> None:
    udp, http = free_udp_port(), free_port(socket.SOCK_STREAM)
    args = ["sim", "--bind", LOCALHOST, *sim_args(udp, vehicles=None)]
    sim = _start_delaygcs(args, "sim: ready", 30.0)
    st = Stack(udp, http, tmp_path / "serve", sim, sim, [sim])
    try:
        with Rammer(udp, sim.ports[1]):
            st.start_serve()
            with st.client() as c:
                wait_until(lambda: vehicles_heard(c), 20, "both vehicles on /vehicles")
                r = post_mission(c, "tracking", duration_s=2)
                assert r.status_code == 201, r.text
                mid = r.json()["id"]
                events = mission_events(c, mid, 90)
                mission = c.get(f"/missions/{mid}").json()
    finally:
        for p in reversed(st.procs):
            p.stop()
    assert mission["status"] == "completed_with_violation", mission
    assert "measured collision violation" in mission["reason"]
    m = mission["metrics"]
    assert m["violation"] == "collision"
    sep = m["separation"]["2"]
    assert sep["min_separation_m"] < thesis.COLLISION_DISTANCE_M
    assert sep["below_collision_count"] >= 1
    violations = [d for k, d in events if k == "separation_violation"]
    assert violations and all(d["sysids"] == [2] for d in violations)
    assert all(d["separation_m"] < thesis.SAFETY_RADIUS_M for d in violations)
    assert len(violations) == sep["below_safety_radius_count"]
    end = next(d for k, d in events if k == "end")
    assert end["status"] == "completed_with_violation"
