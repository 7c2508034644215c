"""Issue 17 acceptance, the spoofing runs: a mission flown by ``delaygcs run`` while another
process on the machine forges telemetry without signing, as an attacker on the same host
can.

The attacker subscribes to the intruder like any ground station (a GCS HEARTBEAT to the
simulator) and, from a third of the way into the mission, re-sends each LOCAL_POSITION_NED
of the intruder (sysid 2) to the GCS with its ``time_boot_ms`` :data:`AHEAD_MS` ahead and
its position :data:`OFFSET_NED_M` away (the intruder "somewhere else", newer than the
genuine report), and a HEARTBEAT of the controlled vehicle (sysid 1) in PX4's AUTO.LAND,
armed, twice a second. Without the reachability gate the GCS planned on the forged
intruder (containment broken, the true separation below the safety radius in the issue's
run); without the route rule the forged AUTO.LAND ended the mission ``vehicle_failsafe``.
Checked: the forged track is flagged within 2 steps of the first forged report, the
mission flies to its goal on the genuine stream, and the truth shows what the method
guarantees (containment, no collision, separation >= the safety radius).
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.steplog import read_jsonl
from tests.helpers.runs import LiveFlight, assert_safe, evaluate, summary_of, wait_steps

pytestmark = [pytest.mark.integration, pytest.mark.slow]

LOCALHOST = "127.0.0.1"
AHEAD_MS = 300
OFFSET_NED_M = np.array([0.0, 40.0, 0.0])
SPOOF_FROM_STEP = 60
"""Steps of the mission flown before the attack starts (6 s of the ~30 s mission)."""
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
"""PX4 custom mode of AUTO.LAND (main mode 4, sub mode 6)."""
ARMED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


class Attacker(threading.Thread):
    """The forging process's work in a thread: subscribe to the intruder, forge (above)."""

    def __init__(self, gcs_port: int, intruder_port: int) -> None:
        super().__init__(name="attacker", daemon=True)
        self.gcs = (LOCALHOST, gcs_port)
        self.intruder = (LOCALHOST, intruder_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOCALHOST, 0))
        self.sock.settimeout(0.05)
        self.as_gcs = mavlink2.MAVLink(None, srcSystem=253, srcComponent=190)
        self.as_intruder = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
        self.as_controlled = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.attack = threading.Event()
        self.stop = threading.Event()
        self.first_forged_unix: float | None = None
        self.forged_positions = 0
        self.forged_heartbeats = 0

    def _send(self, mav: mavlink2.MAVLink, msg: Any, to: tuple[str, int]) -> None:
        self.sock.sendto(bytes(msg.pack(mav)), to)
        mav.seq = (mav.seq + 1) % 256

    def run(self) -> None:
        next_gcs_beat = next_forged_beat = 0.0
        try:
            while not self.stop.is_set():
                now = time.monotonic()
                if now >= next_gcs_beat:  # stay subscribed to the intruder's telemetry
                    next_gcs_beat = now + 1.0
                    beat = mavlink2.MAVLink_heartbeat_message(
                        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                    )
                    self._send(self.as_gcs, beat, self.intruder)
                if self.attack.is_set() and now >= next_forged_beat:
                    next_forged_beat = now + 0.5
                    land = mavlink2.MAVLink_heartbeat_message(
                        mavlink2.MAV_TYPE_QUADROTOR,
                        mavlink2.MAV_AUTOPILOT_PX4,
                        ARMED,
                        PX4_AUTO_LAND,
                        mavlink2.MAV_STATE_ACTIVE,
                        3,
                    )
                    self._send(self.as_controlled, land, self.gcs)
                    self.forged_heartbeats += 1
                try:
                    data = self.sock.recv(65536)
                except TimeoutError:
                    continue
                for msg in self.parser.parse_buffer(data) or []:
                    if (
                        self.attack.is_set()
                        and msg.get_type() == "LOCAL_POSITION_NED"
                        and msg.get_srcSystem() == 2
                    ):
                        self._forge(msg)
        finally:
            self.sock.close()

    def _forge(self, genuine: Any) -> None:
        pos = np.array([genuine.x, genuine.y, genuine.z]) + OFFSET_NED_M
        forged = mavlink2.MAVLink_local_position_ned_message(
            genuine.time_boot_ms + AHEAD_MS, *pos, genuine.vx, genuine.vy, genuine.vz
        )
        if self.first_forged_unix is None:
            self.first_forged_unix = time.time()
        self._send(self.as_intruder, forged, self.gcs)
        self.forged_positions += 1


def test_forged_intruder_track_and_forged_land_do_not_take_the_mission(
    flight: LiveFlight,
) -> None:
    run = flight.run("avoidance", timeout_s=85, extra=("--json",))
    sim = flight.sim(extra=("--param", "SIM_INTR_DELAY_S=8"))
    attacker = Attacker(flight.gcs_port, sim.ports[2])
    attacker.start()
    try:
        wait_steps(flight.steps, SPOOF_FROM_STEP, 60.0)
        attacker.attack.set()
        summary = summary_of(run, 90.0)
    finally:
        attacker.stop.set()
        attacker.join(5.0)
    output = "\n".join(run.lines)
    assert attacker.forged_positions > 10 and attacker.forged_heartbeats > 2, output

    # the forged AUTO.LAND did not end the mission: it flew to its goal
    assert summary["status"] == "goal_reached", output
    assert summary["spoof_suspected"].get("2", 0) > 0, summary

    # flagged within 2 steps of the first forged report
    steps = list(read_jsonl(flight.steps))
    assert attacker.first_forged_unix is not None
    first_after = next(i for i, s in enumerate(steps) if s["t_unix"] >= attacker.first_forged_unix)
    flagged = next(i for i, s in enumerate(steps) if 2 in s["spoof_suspected"])
    assert first_after <= flagged <= first_after + 2, (first_after, flagged)
    assert not any(1 in s["spoof_suspected"] for s in steps)  # the genuine vehicle is not

    # planned on the genuine stream: the method's guarantees against the truth
    assert_safe(evaluate(flight.steps, [flight.truth], 100))
