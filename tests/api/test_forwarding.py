"""MAVLink routing in the service: a ground station on the GCS's port sees the vehicles.

Real sockets on 127.0.0.1: a simulated vehicle (plain pymavlink over UDP) and a
"QGroundControl" peer (sysid 255, type GCS) both talk to the service's link.
"""

from __future__ import annotations

import asyncio
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from api.service import GcsService
from api.settings import Settings
from api.store import MissionStore

pytestmark = pytest.mark.integration


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _heartbeat(sysid: int, mav_type: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1 if sysid != 255 else 190)
    autopilot = (
        mavlink2.MAV_AUTOPILOT_INVALID
        if mav_type == mavlink2.MAV_TYPE_GCS
        else mavlink2.MAV_AUTOPILOT_PX4
    )
    return bytes(mav.heartbeat_encode(mav_type, autopilot, 0, 0, 0).pack(mav))


def _received_sysids(sock: socket.socket) -> set[int]:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    seen: set[int] = set()
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return seen
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "HEARTBEAT":
                seen.add(msg.get_srcSystem())


@pytest.mark.parametrize("forward", [True, False])
def test_ground_station_sees_vehicle_heartbeats_through_the_gcs_port(
    tmp_path: Path, forward: bool
) -> None:
    async def main() -> tuple[set[int], set[int]]:
        port = _free_udp_port()
        settings = Settings(
            listen=f"udpin:127.0.0.1:{port}", data_dir=tmp_path, forward_mavlink=forward
        )
        service = GcsService(settings, MissionStore(tmp_path / "m.sqlite3"), clock=time.time)
        await service.start()
        vehicle, qgc = _sock(), _sock()
        try:
            for _ in range(10):
                vehicle.sendto(_heartbeat(1, mavlink2.MAV_TYPE_QUADROTOR), ("127.0.0.1", port))
                qgc.sendto(_heartbeat(255, mavlink2.MAV_TYPE_GCS), ("127.0.0.1", port))
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.2)
            return _received_sysids(qgc), _received_sysids(vehicle)
        finally:
            vehicle.close()
            qgc.close()
            await service.close()

    at_qgc, at_vehicle = asyncio.run(main())
    if forward:
        assert 1 in at_qgc  # the vehicle's heartbeat reached the other ground station
    else:
        assert 1 not in at_qgc
    assert 1 not in at_vehicle  # a vehicle never gets its own traffic back
