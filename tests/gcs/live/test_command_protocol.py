"""MAVLink's command protocol as the runner speaks it (issue 16 point 4): a command that gets
no COMMAND_ACK is resent with ``confirmation`` 0, 1, 2, ... and the mission ends with the
reason after the configured tries.

The vehicle is a stand-in for the outside world (an autopilot that loses ARM commands), on a
real UDP socket on 127.0.0.1; the runner is the real one.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

from pymavlink.dialects.v20 import common as mavlink2

from bench.stack import free_port
from gcs.live.config import RunnerConfig
from gcs.live.runner import MissionRunner

PX4_OFFBOARD_DISARMED = (mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0x1D, 6 << 16)


class SilentOnArm(threading.Thread):
    """A PX4-looking vehicle (sysid 1) that streams its state, acknowledges every command
    but MAV_CMD_COMPONENT_ARM_DISARM, and records the ``confirmation`` of each ARM it got."""

    def __init__(self, gcs_port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.gcs = ("127.0.0.1", gcs_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.arm_confirmations: list[int] = []
        self.stop = threading.Event()

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.gcs)

    def run(self) -> None:
        t0 = time.monotonic()
        next_hb = next_pos = 0.0
        while not self.stop.is_set():
            now = time.monotonic() - t0
            boot_ms = int(now * 1e3)
            if now >= next_hb:
                mav_type, autopilot, base, custom = PX4_OFFBOARD_DISARMED
                self._send(
                    mavlink2.MAVLink_heartbeat_message(mav_type, autopilot, base, custom, 3, 3)
                )
                self._send(
                    mavlink2.MAVLink_gps_global_origin_message(
                        -353_632_610, 1_491_652_300, 584_000, 0
                    )
                )
                next_hb = now + 1.0
            if now >= next_pos:
                self._send(mavlink2.MAVLink_local_position_ned_message(boot_ms, 0, 0, 0, 0, 0, 0))
                next_pos = now + 0.05
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in mavlink2.MAVLink(None).parse_buffer(data) or ():
                if msg.get_type() != "COMMAND_LONG" or msg.target_system != 1:
                    continue
                if msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.arm_confirmations.append(msg.confirmation)
                    continue  # lost: never acknowledged
                ack = mavlink2.MAVLink_command_ack_message(
                    msg.command,
                    mavlink2.MAV_RESULT_ACCEPTED,
                    0,
                    0,
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                )
                self._send(ack)


def test_an_unanswered_command_is_resent_with_a_growing_confirmation() -> None:
    gcs_port = free_port(socket.SOCK_DGRAM)
    config = RunnerConfig(
        listen=(f"udpin:127.0.0.1:{gcs_port}",),
        intruder_sysids=(),
        guided_limits=False,
        ack_timeout_s=0.3,
        timeout_s=30.0,
    )
    vehicle = SilentOnArm(gcs_port)
    vehicle.start()
    try:
        summary = asyncio.run(MissionRunner(config).run())
    finally:
        vehicle.stop.set()
        vehicle.join(5)
        vehicle.sock.close()
    assert summary.status == "setup_failed", summary
    assert "arm: no COMMAND_ACK from sysid 1 after 3 tries" in (summary.reason or ""), summary
    assert vehicle.arm_confirmations == [0, 1, 2]
