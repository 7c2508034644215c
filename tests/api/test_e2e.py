"""Acceptance over HTTP only: real simulators, a real ``delaygcs serve`` subprocess (uvicorn).

One stack for the module (two simulated vehicles + serve); the tests run in order:
``PUT /link`` reaches the simulators (3), a whole avoidance mission with the
event stream and the logs (1), stop mid-flight and hold (2), kill -9 and
restart with a mission flying (6).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from bench.stack import LOCALHOST
from gcs.live.config import live_mission
from tests.api.conftest import Stack, running_stack, wait_until
from tests.conftest import MavPeer

pytestmark = [pytest.mark.integration, pytest.mark.slow]

UPLINK_MS, DOWNLINK_MS = 100.0, 200.0  # the thesis' delays: 1 and 2 steps of 0.1 s
TERMINAL = ("completed", "stopped", "infeasible", "failed", "aborted")


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with running_stack(tmp_path_factory.mktemp("serve")) as st:
        yield st


def _vehicle(c: httpx.Client, sysid: int) -> dict[str, Any]:
    return next(v for v in c.get("/vehicles").json() if v["sysid"] == sysid)


def _status(c: httpx.Client, mission_id: str) -> dict[str, Any]:
    r = c.get(f"/missions/{mission_id}")
    assert r.status_code == 200
    return dict(r.json())


def test_put_link_sets_sim_params_and_planner_bounds(stack: Stack) -> None:
    with stack.client() as c:
        r = c.put("/link", json={"uplink_ms": UPLINK_MS, "downlink_ms": DOWNLINK_MS})
        assert r.status_code == 200, r.text
        body = r.json()
        applied = {a["sysid"]: a for a in body["applied"]}
        assert sorted(applied) == [1, 2]
        for a in applied.values():  # read back over MAVLink (PARAM_VALUE)
            assert a["simulated"] and a["error"] is None
            # only what the request named is set on the vehicle
            assert a["params"] == {"SIM_LAT_UP_MS": UPLINK_MS, "SIM_LAT_DN_MS": DOWNLINK_MS}
        assert body["planner"]["1"] == {"uplink_ms": UPLINK_MS, "downlink_ms": DOWNLINK_MS}

        # the simulators really delay now: the tracker measures it (while its round trip
        # catches up with the slower link it over-estimates, never under: gcs.link.tracker)
        def downlink_measured() -> bool:
            d = _vehicle(c, 1)["downlink_ms"]
            return d is not None and 0.8 * DOWNLINK_MS < d < DOWNLINK_MS + 60

        wait_until(downlink_measured, 15, "the measured downlink delay to reach the new value")


def test_put_link_leaves_what_it_does_not_name_on_the_vehicle(stack: Stack) -> None:
    """A vehicle's downlink set outside the API (here a ground station's PARAM_SET, as
    ``delaygcs sim --downlink-ms`` would) stays when ``PUT /link`` names only the uplink."""
    peer = MavPeer()
    peer.target = (LOCALHOST, stack.sim.ports[1])
    try:
        outside_ms = DOWNLINK_MS + 100.0

        def set_downlink(value: float) -> None:
            peer.send(mavlink2.MAVLink_param_set_message(1, 1, b"SIM_LAT_DN_MS", value, 9))
            got = peer.wait_for("PARAM_VALUE", 5.0, lambda m: m.param_id == "SIM_LAT_DN_MS")
            assert got is not None and got[1].param_value == value

        set_downlink(outside_ms)
        with stack.client() as c:
            r = c.put("/link", json={"uplink_ms": UPLINK_MS})
            assert r.status_code == 200, r.text
            applied = {a["sysid"]: a for a in r.json()["applied"]}
        assert applied[1]["params"] == {"SIM_LAT_UP_MS": UPLINK_MS}
        peer.send(mavlink2.MAVLink_param_request_read_message(1, 1, b"SIM_LAT_DN_MS", -1))
        got = peer.wait_for("PARAM_VALUE", 5.0, lambda m: m.param_id == "SIM_LAT_DN_MS")
        assert got is not None and got[1].param_value == outside_ms
        set_downlink(DOWNLINK_MS)  # as the module's later tests expect it
    finally:
        peer.close()


class SseReader(threading.Thread):
    """Reads ``/missions/{id}/events`` into a list of (event, data) until ``end``."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.events: list[tuple[str, dict[str, Any]]] = []

    def run(self) -> None:
        event = "message"
        with httpx.stream("GET", self.url, timeout=httpx.Timeout(10.0, read=30.0)) as r:
            assert r.headers["content-type"].startswith("text/event-stream")
            for line in r.iter_lines():
                if line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    self.events.append((event, json.loads(line[5:])))
                    if event == "end":
                        return


def test_avoidance_mission_over_http(stack: Stack) -> None:
    with stack.client() as c:
        r = c.post(
            "/missions", json={"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}
        )
        assert r.status_code == 201, r.text
        m = r.json()
        mid = m["id"]
        assert m["status"] in ("pending", "running")
        assert (m["uplink_ms"], m["downlink_ms"]) == (UPLINK_MS, DOWNLINK_MS)  # from /link
        again = c.post(
            "/missions", json={"kind": "tracking", "controlled_sysid": 1, "intruder_sysids": [2]}
        )
        assert again.status_code == 409  # one flying mission per controlled vehicle
        sse = SseReader(f"{stack.url}/missions/{mid}/events")
        sse.start()
        wait_until(lambda: _status(c, mid)["status"] == "running", 40, "running")
        wait_until(lambda: _status(c, mid)["metrics"]["step"] >= 5, 10, "a few steps")
        pred = c.get(f"/missions/{mid}/predictions").json()
        # one set per plan step of the live horizon (the stopping time, gcs.live.config)
        assert len(pred["horizon"]) == live_mission().horizon_steps
        h = pred["horizon"][0]
        assert np.asarray(h["shape_m2"]).shape == (3, 3)
        assert np.linalg.eigvalsh(np.asarray(h["shape_m2"])).min() > 0
        assert abs(np.linalg.norm(h["halfspace_normal"]) - 1.0) < 1e-6
        assert pred["intruders"][0]["sysid"] == 2
        assert pred["intruders"][0]["age_s"] >= 0.8 * DOWNLINK_MS * 1e-3  # delayed telemetry
        assert [s["plan_index"] for s in pred["horizon"]] == list(
            range(1, live_mission().horizon_steps + 1)
        )
        final = wait_until(
            lambda: (s := _status(c, mid))["status"] in TERMINAL and s, 100, "the end", 0.5
        )
        assert final["status"] == "completed", final
        assert final["metrics"]["goal_reached"] and final["ended_unix"] is not None
        sse.join(15)
        snaps = [d for e, d in sse.events if e == "snapshot"]
        assert sse.events[-1][0] == "end" and sse.events[-1][1]["status"] == "completed"
        steps = final["metrics"]["step"]
        assert len({s["step"] for s in snaps}) >= 0.9 * steps  # about one per control step

        log = c.get(f"/missions/{mid}/log")
        assert log.status_code == 200
        recs = [json.loads(line) for line in log.text.splitlines() if line.strip()]
        tlog = c.get(f"/missions/{mid}/tlog")
        assert tlog.status_code == 200 and len(tlog.content) > 1000
    assert abs(len(recs) - steps) <= 1
    # no collision: measured separation (intruder carried to the own measurement's step)
    seps = []
    for rec in recs:
        own, intr = rec["own"], rec["intruders"][0]
        lead = (own["meas_step"] - intr["meas_step"]) * 0.1
        p_i = np.asarray(intr["pos_ned_m"]) + lead * np.asarray(intr["vel_ned_m_s"])
        seps.append(float(np.linalg.norm(np.asarray(own["pos_ned_m"]) - p_i)))
    assert min(seps) > 0.6  # safety radius
    # containment: each measured intruder position lies in the set predicted for its step
    measured = {i["meas_step"]: np.asarray(i["pos_ned_m"]) for r in recs for i in r["intruders"]}
    ratios = []
    for rec in recs:
        for p in rec["predicted_sets"]:
            x = measured.get(p["target_step"])
            if x is not None:
                d = x - np.asarray(p["center_ned_m"])
                ratios.append(float(d @ np.linalg.solve(np.asarray(p["shape_m2"]), d)))
    assert len(ratios) > 5 * steps
    print(
        f"mission: {steps} steps, min separation {min(seps):.2f} m, "
        f"max containment ratio {max(ratios):.3f} over {len(ratios)} sets"
    )
    assert max(ratios) <= 1.0
    # the tlog is a real MAVLink log with both directions
    path = stack.data_dir / "missions" / mid / "mission.tlog"
    mlog = mavutil.mavlink_connection(str(path))
    types = set()
    while (msg := mlog.recv_match()) is not None:
        types.add(msg.get_type())
    assert {"LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT"} <= types


def test_stop_mid_flight_holds(stack: Stack) -> None:
    with stack.client() as c:
        body = {
            "kind": "avoidance",
            "controlled_sysid": 1,
            "intruder_sysids": [2],
            "goal_ned_m": [0, 0, -10],
        }
        r = c.post("/missions", json=body)
        assert r.status_code == 201, r.text
        mid = r.json()["id"]
        wait_until(lambda: _status(c, mid)["metrics"]["step"] >= 20, 40, "20 steps of flight")
        speed = float(np.linalg.norm(_vehicle(c, 1)["vel_ned_m_s"]))
        assert speed > 0.5  # it was moving
        r = c.post(f"/missions/{mid}/stop", json={})
        assert r.status_code == 200 and r.json()["status"] == "stopped", r.text
        assert c.post(f"/missions/{mid}/stop", json={}).status_code == 409
        t0 = time.monotonic()
        pos = []
        while time.monotonic() - t0 < 3.0:
            pos.append(_vehicle(c, 1)["pos_ned_m"])
            time.sleep(0.1)
    p = np.asarray(pos)
    drift = float(np.linalg.norm(p - p[0], axis=1).max())
    print(f"stop: speed before {speed:.2f} m/s, drift over 3 s after 'stopped' {drift:.3f} m")
    assert drift < 0.5, f"moved {drift:.2f} m after stop (speed before {speed:.1f} m/s)"


def test_restart_with_a_flying_mission(stack: Stack) -> None:
    with stack.client() as c:
        # the vehicle is wherever the module's earlier missions left it: start from there
        # (no flight back to the thesis start first), this test is about the restart
        body = {"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}
        r = c.post("/missions", json=body | {"goto_start": False})
        assert r.status_code == 201, r.text
        mid = r.json()["id"]
        wait_until(lambda: _status(c, mid)["status"] == "running", 30, "running")
        before = [(m["id"], m["status"]) for m in c.get("/missions").json()]
    stack.serve.proc.send_signal(signal.SIGKILL)
    stack.serve.proc.wait(10)
    stack.start_serve()
    with stack.client() as c:
        after = {m["id"]: m for m in c.get("/missions").json()}
    assert after[mid]["status"] == "aborted"
    for old_id, old_status in before:
        if old_id != mid:
            assert after[old_id]["status"] == old_status  # the others kept
    assert (stack.data_dir / "missions" / mid / "steps.jsonl").stat().st_size > 0
