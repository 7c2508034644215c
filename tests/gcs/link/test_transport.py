"""Tests of gcs/link/transport.py over real sockets on 127.0.0.1 (no fixed sleeps)."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, TypeVar

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.address import LinkAddress, parse_address
from gcs.link.codec import MavlinkCodec
from gcs.link.tlog import TlogWriter
from gcs.link.transport import (
    ROUTE_EXPIRY_S,
    ROUTE_HOLD_S,
    Datagram,
    LinkSet,
    TcpLink,
    UdpLink,
    open_link,
)
from tests.helpers.link import pack_next

pytestmark = pytest.mark.integration

HOST = "127.0.0.1"
TIMEOUT_S = 5.0
T = TypeVar("T")


async def _wait(aw: Awaitable[T]) -> T:
    return await asyncio.wait_for(aw, TIMEOUT_S)


class UdpVehicle:
    """A plain non-blocking UDP socket on 127.0.0.1 speaking MAVLink as ``sysid``."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.setblocking(False)
        self.addr = self.sock.getsockname()
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)

    def pack(self, msg: Any) -> bytes:
        return pack_next(self.mav, msg)

    def heartbeat(self) -> bytes:
        return self.pack(self.mav.heartbeat_encode(2, 12, 1, 6 << 16, 4, 3))

    async def recv_msg(self) -> Any:
        loop = asyncio.get_running_loop()
        data, _ = await _wait(loop.sock_recvfrom(self.sock, 65535))
        msgs = self.parser.parse_buffer(data)
        assert msgs is not None and len(msgs) == 1
        return msgs[0]

    def close(self) -> None:
        self.sock.close()


def _sysids(codec: MavlinkCodec, dg: Datagram) -> list[int]:
    d = codec.decode_datagram(dg.data, rx_time_s=dg.rx_time_s, peer=dg.addr)
    return [e.sysid for e in d.events]


def test_two_udp_vehicles_on_one_socket_are_answered_at_their_own_addresses(
    tmp_path: Path,
) -> None:
    async def main() -> None:
        codec = MavlinkCodec()
        tlog = TlogWriter(tmp_path / "gcs.tlog")
        link = UdpLink(parse_address(f"udpin:{HOST}:0"), clock=lambda: 42.0, tlog=tlog)
        await link.start()
        gcs_addr = link.local_address
        v1, v2 = UdpVehicle(1), UdpVehicle(2)
        try:
            v1.sock.sendto(v1.heartbeat(), gcs_addr)
            v2.sock.sendto(v2.heartbeat(), gcs_addr)
            got = [await _wait(link.recv()), await _wait(link.recv())]
            by_sysid = {_sysids(codec, dg)[0]: dg for dg in got}
            assert set(by_sysid) == {1, 2}
            assert by_sysid[1].addr == v1.addr and by_sysid[2].addr == v2.addr
            assert all(dg.rx_time_s == 42.0 for dg in got)
            assert link.routes == {1: v1.addr, 2: v2.addr}

            # each vehicle gets what is addressed to it, nothing else
            assert link.send(2, codec.set_message_interval(2, 32, 10.0))
            assert link.send(1, codec.arm(1, True))
            m1, m2 = await v1.recv_msg(), await v2.recv_msg()
            assert (m1.get_type(), m1.command, m1.target_system) == ("COMMAND_LONG", 400, 1)
            assert (m2.get_type(), m2.command, m2.target_system) == ("COMMAND_LONG", 511, 2)

            # one GCS heartbeat to everybody
            assert link.broadcast(codec.heartbeat()) == 2
            h1, h2 = await v1.recv_msg(), await v2.recv_msg()
            assert h1.get_type() == h2.get_type() == "HEARTBEAT"
            assert h1.get_srcSystem() == 255

            # a corrupted frame claiming sysid 1 from elsewhere does not steal its route
            intruder = UdpVehicle(1)
            bad = bytearray(intruder.heartbeat())
            bad[-1] ^= 0xFF
            intruder.sock.sendto(bytes(bad), gcs_addr)
            await _wait(link.recv())
            assert link.routes[1] == v1.addr
            intruder.close()

            assert not link.send(77, codec.heartbeat())
            stats = link.stats()
            assert (stats.rx_datagrams, stats.tx_datagrams, stats.tx_unroutable) == (3, 4, 1)
        finally:
            v1.close()
            v2.close()
            link.close()
            tlog.close()
        # both directions are in the tlog: 3 frames in (one corrupt, still a frame), 4 out
        assert tlog.records == 7

    asyncio.run(main())


def test_a_route_stays_while_its_vehicle_talks_and_expires_when_it_is_silent() -> None:
    """A second, CRC-valid sender of sysid 1 does not take its route while the vehicle was
    heard within ROUTE_HOLD_S (counted); it does once the vehicle has been silent that long;
    a route silent for ROUTE_EXPIRY_S is forgotten and gets no more heartbeats."""

    async def main() -> None:
        now = [1000.0]
        link = UdpLink(parse_address(f"udpin:{HOST}:0"), clock=lambda: now[0])
        await link.start()
        gcs_addr = link.local_address
        vehicle, forger = UdpVehicle(1), UdpVehicle(1)
        try:
            vehicle.sock.sendto(vehicle.heartbeat(), gcs_addr)
            await _wait(link.recv())
            now[0] += ROUTE_HOLD_S - 0.1
            forger.sock.sendto(forger.heartbeat(), gcs_addr)
            await _wait(link.recv())
            assert link.routes == {1: vehicle.addr} and link.stats().route_holds == 1
            assert link.route_alive(1)
            now[0] += 0.2  # the vehicle silent for longer than the hold: the route may move
            assert not link.route_alive(1)
            forger.sock.sendto(forger.heartbeat(), gcs_addr)
            await _wait(link.recv())
            assert link.routes == {1: forger.addr}
            now[0] += ROUTE_EXPIRY_S + 0.1
            assert link.broadcast(b"x") == 0
            assert link.routes == {} and link.stats().routes_expired == 1
        finally:
            vehicle.close()
            forger.close()
            link.close()

    asyncio.run(main())


def test_linkset_sends_on_the_link_whose_route_is_alive() -> None:
    """A vehicle heard on two links is sent to (and believed from, ``route_of``) on the
    one that carried it within ROUTE_HOLD_S: the other may have gone quiet."""

    async def main() -> None:
        now = [1000.0]
        links = LinkSet((f"udpin:{HOST}:0", f"udpin:{HOST}:0"), clock=lambda: now[0])
        await links.start()
        first, second = links.links
        assert isinstance(first, UdpLink) and isinstance(second, UdpLink)
        v = UdpVehicle(1)
        try:
            v.sock.sendto(v.heartbeat(), first.local_address)
            await _wait(links.recv())
            assert links.route_of(1) == (str(first.address), v.addr)
            now[0] += ROUTE_HOLD_S + 1.0  # quiet on the first, then heard on the second
            v.sock.sendto(v.heartbeat(), second.local_address)
            await _wait(links.recv())
            assert links.route_of(1) == (str(second.address), v.addr)
            assert links.send(1, b"y") and second.stats().tx_datagrams == 1
            assert first.stats().tx_datagrams == 0
        finally:
            v.close()
            links.close()

    asyncio.run(main())


def test_linkset_runs_several_listen_addresses() -> None:
    async def main() -> None:
        codec = MavlinkCodec()
        links = LinkSet([f"udpin:{HOST}:0", f"udpin:{HOST}:0"])
        await links.start()
        a_addr, b_addr = (link.local_address for link in links.links)
        va, vb = UdpVehicle(5), UdpVehicle(6)
        try:
            va.sock.sendto(va.heartbeat(), a_addr)
            vb.sock.sendto(vb.heartbeat(), b_addr)
            got = [await _wait(links.recv()), await _wait(links.recv())]
            assert sorted(_sysids(codec, dg)[0] for dg in got) == [5, 6]
            routes = links.routes()
            assert routes[5] == (str(links.links[0].address), va.addr)
            assert routes[6] == (str(links.links[1].address), vb.addr)
            assert links.send(6, codec.land(6))
            m = await vb.recv_msg()
            assert (m.command, m.target_system) == (mavlink2.MAV_CMD_NAV_LAND, 6)
            assert links.broadcast(codec.heartbeat()) == 2
            assert (await va.recv_msg()).get_type() == "HEARTBEAT"
            assert not links.send(99, codec.heartbeat())
        finally:
            va.close()
            vb.close()
            links.close()

    asyncio.run(main())


def test_udpout_sends_to_its_peer_before_hearing_from_it() -> None:
    async def main() -> None:
        vehicle = UdpVehicle(1)
        link = open_link(LinkAddress(kind="udpout", host=HOST, port=vehicle.addr[1]))
        assert isinstance(link, UdpLink)
        await link.start()
        try:
            assert link.broadcast(MavlinkCodec().heartbeat()) == 1
            assert (await vehicle.recv_msg()).get_type() == "HEARTBEAT"
            vehicle.sock.sendto(vehicle.heartbeat(), link.local_address)
            dg = await _wait(link.recv())
            assert dg.addr == vehicle.addr and link.routes == {1: vehicle.addr}
        finally:
            vehicle.close()
            link.close()

    asyncio.run(main())


async def _served_client(
    serve: Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]],
) -> tuple[asyncio.Server, TcpLink]:
    """A local asyncio TCP server running ``serve`` (standing in for ArduPilot SITL's
    tcp:5760) and a started ``tcp`` client link connected to it."""
    server = await asyncio.start_server(serve, HOST, 0)
    port = server.sockets[0].getsockname()[1]
    link = open_link(f"tcp:{HOST}:{port}")
    assert isinstance(link, TcpLink)
    await link.start()
    return server, link


def test_tcp_client_splits_the_stream_into_frames() -> None:
    """Against a local asyncio TCP server standing in for ArduPilot SITL's tcp:5760."""

    async def main() -> None:
        veh = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        frames = []
        for k in range(5):
            frames.append(bytes(veh.local_position_ned_encode(k, 1.0, 2.0, 3.0, 0, 0, 0).pack(veh)))
            veh.seq += 1
        stream = b"".join(frames)
        received = asyncio.Queue[bytes]()

        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            # awkward chunking: a frame split across writes, two frames in one write
            for a, b in ((0, 7), (7, 30), (30, len(stream))):
                writer.write(stream[a:b])
                await writer.drain()
            received.put_nowait(await reader.read(1024))
            writer.close()

        server, link = await _served_client(serve)
        try:
            got = [await _wait(link.recv()) for _ in frames]
            assert [dg.data for dg in got] == frames
            codec = MavlinkCodec()
            events = [
                codec.decode_datagram(dg.data, rx_time_s=1.0, peer=dg.addr).events[0] for dg in got
            ]
            assert [e.time_boot_ms for e in events] == [0, 1, 2, 3, 4]  # type: ignore[attr-defined]
            assert 1 in link.routes
            assert link.send(1, codec.heartbeat())
            data = await _wait(received.get())
            msg = mavlink2.MAVLink(None).parse_buffer(data)
            assert msg is not None and msg[0].get_type() == "HEARTBEAT"
        finally:
            link.close()
            server.close()
            await server.wait_closed()

    asyncio.run(main())


def test_tcp_client_connects_again_after_the_server_dropped_it() -> None:
    """An autopilot that restarts closes our connection: the link connects again by itself
    (with backoff, counted), the route of the dead connection is gone meanwhile, and a
    closed link stops trying."""

    async def main() -> None:
        veh = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        connections = asyncio.Queue[asyncio.StreamWriter]()

        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            connections.put_nowait(writer)

        server, link = await _served_client(serve)
        try:
            first = await _wait(connections.get())
            first.write(pack_next(veh, veh.heartbeat_encode(2, 3, 0, 0, 4)))
            await _wait(link.recv())
            assert 1 in link.routes
            first.close()  # the autopilot restarts
            second = await _wait(connections.get())
            assert link.stats().reconnects == 1
            assert 1 not in link.routes  # learned again from the new connection's traffic
            second.write(pack_next(veh, veh.heartbeat_encode(2, 3, 0, 0, 4)))
            await _wait(link.recv())
            assert link.routes[1] == link.connected[0]
        finally:
            link.close()
        second.close()  # after close(): no new connection comes
        await asyncio.sleep(2 * TcpLink.RECONNECT_BACKOFF_S[0])
        assert connections.empty() and link.stats().reconnects == 1
        server.close()
        await server.wait_closed()

    asyncio.run(main())


def test_tcpin_accepts_a_client_and_answers_it() -> None:
    async def main() -> None:
        link = open_link(f"tcpin:{HOST}:0")
        assert isinstance(link, TcpLink)
        await link.start()
        try:
            reader, writer = await asyncio.open_connection(*link.local_address)
            veh = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
            writer.write(bytes(veh.heartbeat_encode(2, 3, 1, 4, 4, 3).pack(veh)))
            await writer.drain()
            dg = await _wait(link.recv())
            assert dg.addr == writer.get_extra_info("sockname")
            assert link.send(3, MavlinkCodec().heartbeat())
            data = await _wait(reader.read(1024))
            msgs = mavlink2.MAVLink(None).parse_buffer(data)
            assert msgs is not None and msgs[0].get_srcSystem() == 255
            writer.close()
        finally:
            link.close()

    asyncio.run(main())


@pytest.mark.parametrize(
    ("text", "kind", "host", "port"),
    [
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udp:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),  # like pymavlink: udp = listen
        ("udpout:10.0.0.2:14555", "udpout", "10.0.0.2", 14555),
        ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
        ("tcpin:0.0.0.0:5760", "tcpin", "0.0.0.0", 5760),
        ("UDPIN:[::1]:14550", "udpin", "::1", 14550),
    ],
)
def test_parse_address(text: str, kind: str, host: str, port: int) -> None:
    a = parse_address(text)
    assert (a.kind, a.host, a.port) == (kind, host, port)
    assert parse_address(str(a)) == a


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("serial:/dev/ttyUSB0:57600", "unknown link kind"),
        ("udpin:14550", "HOST:PORT"),
        ("udpin::14550", "empty host"),
        ("udpin:localhost", "HOST:PORT"),
        ("udpin:localhost:abc", "bad port"),
        ("udpin:localhost:70000", "port must be"),
        ("udpout:localhost:0", "needs a port"),
        ("localhost:14550", "unknown link kind"),
        ("udpin", "must look like"),
        ("udpin:[::1:14550", "IPv6"),
    ],
)
def test_parse_address_errors(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_address(text)
