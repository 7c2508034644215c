"""The ground link cuts every received datagram into frames once.

A real UDP link on 127.0.0.1 with two missions' tlogs attached: routing, both tlogs
and the codec read the one cut the transport made (:class:`gcs.link.framing.Framing`),
so :func:`gcs.link.framing.split_frames` runs once per datagram however many
consumers there are.
"""

from __future__ import annotations

import asyncio
import socket
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import framing
from gcs.link.tlog import TlogWriter
from gcs.live import ground_link
from gcs.live.ground_link import VIEW_STREAMS_HZ, GroundLink
from tests.conftest import LOCALHOST
from tests.helpers.link import pack_next

pytestmark = pytest.mark.integration


def test_each_datagram_is_cut_once_for_routes_codec_and_every_tlog(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cuts: list[int] = []
    real_split = framing.split_frames

    def counting_split(buf: bytes | bytearray) -> tuple[list[tuple[int, int, bool]], int]:
        cuts.append(len(buf))
        return real_split(buf)

    # wherever a module holds the splitter (imported by name or not), count it there
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] in ("gcs", "api") and getattr(module, "split_frames", None) is (
            real_split
        ):
            monkeypatch.setattr(module, "split_frames", counting_split)
    vehicle = mavlink2.MAVLink(None, 7, 1)
    datagrams = [
        pack_next(vehicle, vehicle.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4, 3))
        + pack_next(vehicle, vehicle.local_position_ned_encode(1000 + i, i, 0.0, -10.0, 1, 0, 0))
        for i in range(5)
    ]

    async def fly() -> tuple[GroundLink, int]:
        ground = GroundLink([f"udpin:{LOCALHOST}:0"])
        await ground.links.start()
        writers = [TlogWriter(tmp_path / f"m{i}.tlog") for i in range(2)]
        for w in writers:
            ground.tlog.attach(w)
        decoded: list[int] = []
        ground.subscribe(lambda dg, dec: decoded.append(len(dec.events)))
        (link,) = ground.links.links
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for data in datagrams:
                sock.sendto(data, link.local_address)
            for _ in range(200):
                if len(decoded) == len(datagrams):
                    break
                await asyncio.sleep(0.01)
        finally:
            sock.close()
            await ground.close()
            for w in writers:
                assert w.records == 2 * len(datagrams)
                w.close()
        return ground, sum(decoded)

    ground, events = asyncio.run(fly())
    assert events == 2 * len(datagrams)  # both frames of every datagram decoded
    assert 7 in ground.links.links[0].routes  # the route learned from the same cut
    assert cuts == [len(d) for d in datagrams]  # one cut per datagram, nothing else


async def _ground_and_vehicle_socket() -> tuple[GroundLink, Any, socket.socket]:
    """A started ground link on one udpin link, the link, and a non-blocking vehicle socket
    on loopback."""
    ground = GroundLink([f"udpin:{LOCALHOST}:0"])
    await ground.links.start()
    (link,) = ground.links.links
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOCALHOST, 0))
    sock.setblocking(False)
    return ground, link, sock


def test_a_vehicle_s_timesync_request_is_answered_with_our_clock() -> None:
    """As QGroundControl does: tc1 our time (ns), ts1 echoed; a second request within
    TIMESYNC_ANSWER_MIN_S of the first is not answered (a flood gets no more)."""
    vehicle = mavlink2.MAVLink(None, 7, 1)

    async def ask() -> list[Any]:
        ground, link, sock = await _ground_and_vehicle_socket()
        parser, replies = mavlink2.MAVLink(None), []  # our codec drops frames from sysid 255
        try:
            hb = pack_next(vehicle, vehicle.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4, 3))
            for ts1 in (111, 222):
                req = pack_next(vehicle, vehicle.timesync_encode(0, ts1))
                sock.sendto(hb + req, link.local_address)
                await asyncio.sleep(0.05)
            for _ in range(50):
                await asyncio.sleep(0.01)
                try:
                    data, _ = sock.recvfrom(4096)
                except BlockingIOError:
                    continue
                msgs = parser.parse_buffer(data) or []
                replies += [m for m in msgs if m.get_type() == "TIMESYNC"]
        finally:
            sock.close()
            await ground.close()
        return replies

    t0 = time.time()
    replies = asyncio.run(ask())
    answers = [r for r in replies if r.tc1 != 0]  # our own requests go out too
    assert [a.ts1 for a in answers] == [111]
    assert t0 - 1 <= answers[0].tc1 * 1e-9 <= time.time()


def test_a_restarted_vehicle_is_asked_for_its_streams_again() -> None:
    """An autopilot forgets the stream rates it was asked for when it boots: once the tracker
    sees its boot time go back, the ground link asks for the kept streams again (real UDP)."""
    vehicle = mavlink2.MAVLink(None, 7, 1)
    streams = ((mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0), (2, 2.0))

    def telemetry(time_boot_ms: int) -> bytes:
        return pack_next(vehicle, vehicle.heartbeat_encode(2, 3, 1, 4, 4, 3)) + pack_next(
            vehicle, vehicle.local_position_ned_encode(time_boot_ms, 0.0, 0.0, -10.0, 0, 0, 0)
        )

    async def fly() -> list[tuple[int, float]]:
        ground = GroundLink([f"udpin:{LOCALHOST}:0"])
        await ground.links.start()
        (link,) = ground.links.links
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((LOCALHOST, 0))
        sock.settimeout(2.0)
        asked: list[tuple[int, float]] = []
        try:
            for t_ms in (500_000, 500_100):
                sock.sendto(telemetry(t_ms), link.local_address)
            await asyncio.sleep(0.1)
            ground.keep_streams(7, streams)
            assert ground.renew_streams() == 0  # not restarted
            for i in range(ground.tracker.config.confirm_samples):  # booted again
                sock.sendto(telemetry(1_000 + 20 * i), link.local_address)
            await asyncio.sleep(0.1)
            assert ground.tracker.reboots(7) == 1
            assert ground.renew_streams() == 1
            assert ground.renew_streams() == 0  # once per restart
            asked += await _intervals_asked(sock, len(streams))
        finally:
            sock.close()
            await ground.close()
        return asked

    asked = asyncio.run(fly())
    assert sorted(asked) == sorted((m, pytest.approx(hz)) for m, hz in streams)


def test_a_vehicle_is_asked_for_the_view_streams_it_does_not_send() -> None:
    """``serve``'s greeting (issue 20 point 5): a vehicle heard for 2 s that streams its
    position but nothing else is asked, once, for the other view streams (real UDP, a fake
    clock); a stream it sends is left at its own rate."""
    now = [1_700_000_000.0]
    vehicle = mavlink2.MAVLink(None, 7, 1)

    def telemetry(time_boot_ms: int) -> bytes:
        return pack_next(vehicle, vehicle.heartbeat_encode(2, 3, 1, 4, 4, 3)) + pack_next(
            vehicle, vehicle.local_position_ned_encode(time_boot_ms, 0.0, 0.0, -10.0, 0, 0, 0)
        )

    async def fly() -> tuple[list[list[int]], list[tuple[int, float]]]:
        ground = GroundLink(
            [f"udpin:{LOCALHOST}:0"], clock=lambda: now[0], greet_streams=VIEW_STREAMS_HZ
        )
        await ground.links.start()
        (link,) = ground.links.links
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((LOCALHOST, 0))
        sock.settimeout(2.0)
        greeted: list[list[int]] = []
        asked: list[tuple[int, float]] = []
        try:
            for i in range(30):  # 3 s of position reports at 10 Hz
                sock.sendto(telemetry(10_000 + 100 * i), link.local_address)
                await asyncio.sleep(0.005)
                now[0] += 0.1
                if i % 10 == 0:
                    greeted.append(ground.greet(ground.tracker.vehicles()))
            greeted.append(ground.greet(ground.tracker.vehicles()))
            asked += await _intervals_asked(sock, len(VIEW_STREAMS_HZ) - 1)
        finally:
            sock.close()
            await ground.close()
        return greeted, asked

    greeted, asked = asyncio.run(fly())
    assert greeted[:2] == [[], []]  # heard for less than 2 s
    assert [g for g in greeted if g] == [[7]]  # then asked, once
    expected = [(m, hz) for m, hz in VIEW_STREAMS_HZ if m != 32]  # 32: LOCAL_POSITION_NED
    assert sorted(asked) == sorted((m, pytest.approx(hz)) for m, hz in expected)


async def _intervals_asked(sock: socket.socket, n: int) -> list[tuple[int, float]]:
    """The first ``n`` SET_MESSAGE_INTERVAL requests the vehicle's socket gets, (msgid, Hz)."""
    asked: list[tuple[int, float]] = []
    parser = mavlink2.MAVLink(None)
    while len(asked) < n:
        data = await asyncio.get_running_loop().run_in_executor(None, sock.recv, 4096)
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "COMMAND_LONG" and msg.command == 511:
                asked.append((int(msg.param1), 1e6 / msg.param2))
    return asked


@pytest.mark.serial  # its silences and their absence are real time: no CPU contention
def test_a_vehicle_heard_after_a_silence_is_asked_for_its_clock_until_a_slip_is_settled() -> None:
    """Real UDP, no heartbeat loop (no TIMESYNC of the 1 Hz period): a vehicle heard again
    after TIMESYNC_PROBE_GAP_S is asked for a TIMESYNC at once; when its answer says its
    clock slipped, it is asked again at once and the second answer moves the mapping; a
    request not answered is not repeated within TIMESYNC_PROBE_WAIT_S."""
    vehicle = mavlink2.MAVLink(None, 7, 1)
    boot_unix = time.time() - 100.0
    lag_s = 0.0

    def frames() -> bytes:
        boot_ms = round((time.time() - boot_unix - lag_s) * 1e3)
        return pack_next(vehicle, vehicle.heartbeat_encode(2, 3, 1, 4, 4, 3)) + pack_next(
            vehicle, vehicle.local_position_ned_encode(boot_ms, 0.0, 0.0, -10.0, 0, 0, 0)
        )

    async def answer(sock: socket.socket, addr: Any, parser: Any, *, answering: bool = True) -> int:
        """Answer every TIMESYNC request that arrives within 0.1 s; how many (asked)."""
        n = 0
        for _ in range(10):
            await asyncio.sleep(0.01)
            while True:
                try:
                    data, _ = sock.recvfrom(4096)
                except BlockingIOError:
                    break
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "TIMESYNC" and m.tc1 == 0:
                        n += 1
                        if not answering:
                            continue
                        tc1 = round((time.time() - boot_unix - lag_s) * 1e9)
                        sock.sendto(pack_next(vehicle, vehicle.timesync_encode(tc1, m.ts1)), addr)
        return n

    async def fly() -> tuple[list[int], int, int]:
        nonlocal lag_s
        ground, link, sock = await _ground_and_vehicle_socket()
        parser = mavlink2.MAVLink(None)
        asked: list[int] = []
        try:
            sock.sendto(frames(), link.local_address)
            asked.append(await answer(sock, link.local_address, parser))  # first heard: none
            for k in range(6):
                if k == 5:
                    lag_s = 0.2  # the vehicle's physics paused for 0.2 s
                await asyncio.sleep(ground_link.TIMESYNC_PROBE_GAP_S + 0.05)
                sock.sendto(frames(), link.local_address)
                asked.append(await answer(sock, link.local_address, parser))
            sock.sendto(frames(), link.local_address)  # no silence, no suspicion
            asked.append(await answer(sock, link.local_address, parser))
            snap = ground.tracker.snapshot(7, time.time())
            # unanswered: after two more silences within TIMESYNC_PROBE_WAIT_S, one request
            for _ in range(2):
                await asyncio.sleep(ground_link.TIMESYNC_PROBE_GAP_S + 0.05)
                sock.sendto(frames(), link.local_address)
                asked.append(await answer(sock, link.local_address, parser, answering=False))
        finally:
            sock.close()
            await ground.close()
        return asked, snap.counters.clock_slips, ground.timesync_probes

    asked, slips, probes = asyncio.run(fly())
    assert asked == [0, 1, 1, 1, 1, 1, 2, 0, 1, 0]
    assert slips == 1
    assert probes == 8
