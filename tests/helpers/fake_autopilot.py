"""An autopilot of the outside world on a real UDP socket on 127.0.0.1: one that loses
commands, or whose EKF never gets a position. For tests of how the GCS copes with such a
vehicle; our own simulator (``delaygcs sim``) is the well-behaved one."""

from __future__ import annotations

import socket
import threading
import time
from typing import Any, Self

from pymavlink.dialects.v20 import common as mavlink2

PX4_OFFBOARD_DISARMED = (mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0x1D, 6 << 16)


class LoopbackPeer(threading.Thread):
    """A MAVLink peer of the outside world in a thread, on its own UDP socket on 127.0.0.1
    (sysid ``sysid``, sending to ``to``); a context manager that starts and stops it."""

    def __init__(self, to: tuple[str, int], sysid: int, name: str) -> None:
        super().__init__(daemon=True, name=name)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.gcs = to
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.stop = threading.Event()

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop.set()
        self.join(5)
        self.sock.close()

    def accept(self, command: Any) -> Any:
        """The COMMAND_ACK (ACCEPTED) of a COMMAND_LONG, addressed to its sender."""
        return mavlink2.MAVLink_command_ack_message(
            command.command,
            mavlink2.MAV_RESULT_ACCEPTED,
            0,
            0,
            command.get_srcSystem(),
            command.get_srcComponent(),
        )


class FakeAutopilot(LoopbackPeer):
    """A PX4-looking vehicle (``sysid``, 1 by default) sending heartbeats, its origin and
    (``positions``) LOCAL_POSITION_NED at 20 Hz to the GCS at 127.0.0.1:``gcs_port``; it
    acknowledges every command but, unless ``ack_arm``, MAV_CMD_COMPONENT_ARM_DISARM, and
    records the ``confirmation`` of each ARM it got."""

    def __init__(
        self, gcs_port: int, *, sysid: int = 1, positions: bool = True, ack_arm: bool = False
    ) -> None:
        super().__init__(("127.0.0.1", gcs_port), sysid, "fake-autopilot")
        self.positions, self.ack_arm = positions, ack_arm
        self.arm_confirmations: list[int] = []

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
            if self.positions and now >= next_pos:
                self._send(mavlink2.MAVLink_local_position_ned_message(boot_ms, 0, 0, 0, 0, 0, 0))
                next_pos = now + 0.05
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in mavlink2.MAVLink(None).parse_buffer(data) or ():
                if msg.get_type() != "COMMAND_LONG" or msg.target_system != self.mav.srcSystem:
                    continue
                if msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.arm_confirmations.append(msg.confirmation)
                    if not self.ack_arm:
                        continue  # lost: never acknowledged
                self._send(self.accept(msg))
