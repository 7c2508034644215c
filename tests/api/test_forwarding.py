"""MAVLink forwarding in the service, as a router (api/forwarding.py, issue 17 point 1).

Real sockets on 127.0.0.1: a simulated vehicle (plain pymavlink over UDP), ground stations
(sysid 255, type GCS) and strangers talking to the service's link.
"""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from api.service import GcsService
from api.settings import Settings
from api.store import MissionStore
from gcs.link.tlog import TlogWriter

pytestmark = pytest.mark.integration
HOST = "127.0.0.1"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, 0))
    s.setblocking(False)
    return s


def _frame(sysid: int, build: Callable[[mavlink2.MAVLink], Any]) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1 if sysid != 255 else 190)
    return bytes(build(mav).pack(mav))


def _heartbeat(sysid: int, mav_type: int) -> bytes:
    autopilot = (
        mavlink2.MAV_AUTOPILOT_INVALID
        if mav_type == mavlink2.MAV_TYPE_GCS
        else mavlink2.MAV_AUTOPILOT_PX4
    )
    return _frame(sysid, lambda m: m.heartbeat_encode(mav_type, autopilot, 0, 0, 0))


def _drain(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            return out


def _types(datagrams: list[bytes]) -> list[tuple[int, str]]:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return [(m.get_srcSystem(), m.get_type()) for d in datagrams for m in mav.parse_buffer(d) or []]


Scenario = Callable[[GcsService, int], Awaitable[Any]]


def _with_service(tmp_path: Path, scenario: Scenario, **settings: Any) -> Any:
    async def main() -> Any:
        port = _free_udp_port()
        cfg = Settings(listen=f"udpin:{HOST}:{port}", data_dir=tmp_path, **settings)
        service = GcsService(cfg, MissionStore(tmp_path / "m.sqlite3"), clock=time.time)
        await service.start()
        try:
            return await scenario(service, port)
        finally:
            await service.close()

    return asyncio.run(main())


async def _vehicle_beats(vehicle: socket.socket, port: int, n: int = 10) -> None:
    for _ in range(n):
        vehicle.sendto(_heartbeat(1, mavlink2.MAV_TYPE_QUADROTOR), (HOST, port))
        await asyncio.sleep(0.03)
    await asyncio.sleep(0.2)


@pytest.mark.parametrize(
    ("learn", "forward_mavlink", "reaches"),
    [(True, True, True), (False, True, False), (True, False, False)],
    ids=["learn", "default", "off"],
)
def test_a_ground_station_announcing_itself_is_forwarded_to_only_when_learning(
    tmp_path: Path, learn: bool, forward_mavlink: bool, reaches: bool
) -> None:
    async def scenario(service: GcsService, port: int) -> tuple[list[bytes], list[bytes]]:
        vehicle, qgc = _sock(), _sock()
        try:
            qgc.sendto(_heartbeat(255, mavlink2.MAV_TYPE_GCS), (HOST, port))
            await asyncio.sleep(0.1)
            await _vehicle_beats(vehicle, port)
            return _drain(qgc), _drain(vehicle)
        finally:
            vehicle.close()
            qgc.close()

    at_qgc, at_vehicle = _with_service(
        tmp_path, scenario, forward_learn=learn, forward_mavlink=forward_mavlink
    )
    assert ((1, "HEARTBEAT") in _types(at_qgc)) is reaches
    assert (1, "HEARTBEAT") not in _types(at_vehicle)  # never its own traffic back


def test_a_stranger_gets_nothing_back(tmp_path: Path) -> None:
    """One CRC-valid frame that is not a GCS HEARTBEAT (and garbage) from a stranger: not a
    single datagram comes back, even with learning on."""

    async def scenario(service: GcsService, port: int) -> tuple[list[bytes], list[bytes], int]:
        vehicle, stranger, claimer = _sock(), _sock(), _sock()
        try:
            stranger.sendto(b"\x00garbage", (HOST, port))
            stranger.sendto(_frame(255, lambda m: m.ping_encode(0, 0, 0, 0)), (HOST, port))
            # a heartbeat of a vehicle type claims a vehicle: it is sent no vehicle's traffic
            claimer.sendto(_heartbeat(200, mavlink2.MAV_TYPE_QUADROTOR), (HOST, port))
            await _vehicle_beats(vehicle, port)
            return _drain(stranger), _drain(claimer), service.forwarder.counters.ignored
        finally:
            for s in (vehicle, stranger, claimer):
                s.close()

    got, claimed, ignored = _with_service(tmp_path, scenario, forward_learn=True)
    assert got == []
    assert ignored == 2
    # the claimer gets only what the GCS itself sends a vehicle (its heartbeat, TIMESYNC)
    assert [t for t in _types(claimed) if t[0] != 255] == []


def test_strangers_get_not_even_the_gcs_heartbeat(tmp_path: Path) -> None:
    """Issue 17's first acceptance point, over two GCS heartbeat periods: a stranger's GCS
    HEARTBEAT (any sysid) or other CRC-valid frame makes it no heartbeat target; the vehicle
    gets the heartbeat and the TIMESYNC request each period."""

    async def scenario(service: GcsService, port: int) -> tuple[list[bytes], list[bytes]]:
        vehicle, strangers = _sock(), [_sock() for _ in range(3)]
        try:
            strangers[0].sendto(_heartbeat(77, mavlink2.MAV_TYPE_GCS), (HOST, port))
            strangers[1].sendto(_frame(66, lambda m: m.ping_encode(0, 0, 0, 0)), (HOST, port))
            strangers[2].sendto(_heartbeat(254, mavlink2.MAV_TYPE_GCS), (HOST, port))
            for _ in range(5):
                await _vehicle_beats(vehicle, port, n=1)
                await asyncio.sleep(0.3)
            return [d for s in strangers for d in _drain(s)], _drain(vehicle)
        finally:
            for s in (vehicle, *strangers):
                s.close()

    at_strangers, at_vehicle = _with_service(tmp_path, scenario)
    assert at_strangers == []
    got = _types(at_vehicle)
    assert got.count((255, "HEARTBEAT")) >= 2 and (255, "TIMESYNC") in got


def test_a_named_ground_station_gets_every_datagram_and_commands_the_vehicle(
    tmp_path: Path,
) -> None:
    qgc = _sock()
    named = f"udpout:{HOST}:{qgc.getsockname()[1]}"

    async def scenario(service: GcsService, port: int) -> tuple[list[bytes], list[bytes]]:
        vehicle = _sock()
        tlog = TlogWriter(tmp_path / "mission.tlog")
        service.ground.tlog.attach(tlog)
        try:
            await _vehicle_beats(vehicle, port)  # the station said nothing: it is named
            at_qgc = _drain(qgc)
            arm = _frame(255, lambda m: m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            qgc.sendto(arm, (HOST, port))
            await asyncio.sleep(0.3)
            at_vehicle = _drain(vehicle)
        finally:
            service.ground.tlog.detach(tlog)
            tlog.close()
            vehicle.close()
        return at_qgc, at_vehicle

    try:
        at_qgc, at_vehicle = _with_service(tmp_path, scenario, forward=[named])
    finally:
        qgc.close()
    assert _types(at_qgc).count((1, "HEARTBEAT")) == 10
    assert (255, "COMMAND_LONG") in _types(at_vehicle)
    # the mission's tlog holds what the GCS itself sent and received, not the forwarded copies
    sent = [
        m.get_type()
        for m in iter(mavlink2_tlog(tmp_path / "mission.tlog"))
        if m.get_srcSystem() == 255 and m.get_type() == "COMMAND_LONG"
    ]
    assert sent == ["COMMAND_LONG"]  # received once from the station; the copy not logged


def mavlink2_tlog(path: Path) -> list[Any]:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    log.close()
    return out


def test_learnt_peers_are_capped_and_share_the_vehicles_bytes(tmp_path: Path) -> None:
    """Six ground stations announce themselves: four are learnt (the cap), two refused;
    together the learnt ones receive no more vehicle bytes than the vehicle sent."""

    async def scenario(service: GcsService, port: int) -> tuple[list[list[bytes]], int, int]:
        vehicle = _sock()
        peers = [_sock() for _ in range(6)]
        try:
            for p in peers:
                p.sendto(_heartbeat(255, mavlink2.MAV_TYPE_GCS), (HOST, port))
            await asyncio.sleep(0.1)
            sent = 0
            for _ in range(20):
                data = _heartbeat(1, mavlink2.MAV_TYPE_QUADROTOR)
                vehicle.sendto(data, (HOST, port))
                sent += len(data)
                await asyncio.sleep(0.02)
            await asyncio.sleep(0.2)
            return [_drain(p) for p in peers], sent, service.forwarder.counters.refused_learn
        finally:
            vehicle.close()
            for p in peers:
                p.close()

    got, sent, refused = _with_service(tmp_path, scenario, forward_learn=True)
    vehicle_bytes = [sum(len(d) for d in ds if (1, "HEARTBEAT") in _types([d])) for ds in got]
    assert refused == 2
    assert sum(1 for b in vehicle_bytes if b > 0) == 4
    assert sum(vehicle_bytes) <= sent
