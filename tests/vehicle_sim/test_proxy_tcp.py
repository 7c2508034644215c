"""vehicle_sim/proxy.py with a TCP vehicle (issue 20 point 3): the proxy connects to the
vehicle's TCP server, delays both directions as for UDP, sends each frame as one datagram
to the GCS, and connects again when the vehicle restarts.

The vehicle is the outside world (an autopilot's TCP port, as ArduPilot SITL's 5760): an
asyncio TCP server on 127.0.0.1 that sends a frame every 20 ms and records what it gets;
the GCS a recording UDP endpoint. ArduCopter SITL itself flies through this path in
``tests/autopilot/test_arducopter.py::test_through_proxy``.
"""

from __future__ import annotations

import asyncio
import socket

from pymavlink.dialects.v20 import common as mavlink2

from bench.stack import free_port
from gcs.link.framing import split_frames
from tests.conftest import LOCALHOST
from tests.helpers.proxy import Recorder
from vehicle_sim.latency import DelayConfig
from vehicle_sim.proxy import LatencyProxy, ProxyConfig

UP_MS, DOWN_MS = 80.0, 150.0


class _TcpVehicle:
    """A TCP server sending HEARTBEATs (two per write, so frames straddle nothing but share
    writes) and recording (loop time, bytes) of what it receives."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.got: list[tuple[float, bytes]] = []
        self.sent_at: list[float] = []
        self.server: asyncio.Server | None = None
        self.tasks: set[asyncio.Task[None]] = set()
        self.writers: list[asyncio.StreamWriter] = []
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    async def start(self) -> None:
        self.server = await asyncio.start_server(self._serve, LOCALHOST, self.port)

    async def stop(self) -> None:
        assert self.server is not None
        self.server.close()
        for t in self.tasks:
            t.cancel()
        for w in self.writers:
            w.close()  # the restart drops the connection
        await asyncio.sleep(0.05)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        self.writers.append(writer)

        async def feed() -> None:
            while True:
                hb = mavlink2.MAVLink_heartbeat_message(2, 3, 0x81, 4, 4, 3)
                writer.write(hb.pack(self.mav) + hb.pack(self.mav))
                self.sent_at.append(loop.time())
                await asyncio.sleep(0.02)

        task = loop.create_task(feed())
        self.tasks.add(task)
        try:
            while data := await reader.read(65536):
                self.got.append((loop.time(), data))
        finally:
            task.cancel()
            writer.close()


def test_a_tcp_vehicle_is_delayed_both_ways_and_reconnected_after_a_restart() -> None:
    async def fly() -> None:
        loop = asyncio.get_running_loop()
        port = free_port(socket.SOCK_STREAM)
        vehicle = _TcpVehicle(port)
        await vehicle.start()
        gcs_tr, gcs = await loop.create_datagram_endpoint(Recorder, local_addr=(LOCALHOST, 0))
        proxy = LatencyProxy(
            ProxyConfig(
                listen=(LOCALHOST, 0),
                vehicle=(LOCALHOST, port),
                vehicle_tcp=True,
                gcs=gcs_tr.get_extra_info("sockname")[:2],
                uplink=DelayConfig(delay_ms=UP_MS),
                downlink=DelayConfig(delay_ms=DOWN_MS),
            )
        )
        try:
            listen, gcs_side = await proxy.start()
            assert listen == (LOCALHOST, port)
            await asyncio.sleep(0.6)
            # downlink: one datagram per frame, none sooner than the delay after the first write
            assert gcs.got, "nothing came down"
            first_rx = gcs.got[0][0]
            assert first_rx - vehicle.sent_at[0] >= DOWN_MS * 1e-3 - 0.005
            for _, data, _ in gcs.got:
                spans, rest = split_frames(data)
                assert rest == len(data) and [f for *_, f in spans] == [True]
            # uplink: a GCS frame reaches the vehicle's stream after the delay
            cmd = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(
                mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
            )
            t_send = loop.time()
            gcs.send(cmd, gcs_side)
            await asyncio.sleep(0.3)
            arrived = [t for t, data in vehicle.got if cmd in data]
            assert arrived and arrived[0] - t_send >= UP_MS * 1e-3 - 0.005
            # the vehicle restarts: the proxy connects again and the telemetry comes back
            await vehicle.stop()
            await asyncio.sleep(0.3)
            n_before = len(gcs.got)
            restarted = _TcpVehicle(port)
            await restarted.start()
            await asyncio.sleep(1.5)
            assert proxy.stats.tcp_connects == 2
            assert len(gcs.got) > n_before + 10
            await restarted.stop()
        finally:
            proxy.close()
            gcs_tr.close()
            await asyncio.sleep(0.05)

    asyncio.run(fly())
