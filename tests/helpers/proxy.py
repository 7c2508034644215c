"""A :class:`~vehicle_sim.proxy.LatencyProxy` run in-process between two recording UDP
endpoints on 127.0.0.1, a vehicle's and a GCS's (:func:`start_proxy_rig`)."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

from tests.conftest import LOCALHOST
from vehicle_sim.proxy import LatencyProxy, ProxyConfig

Addr = tuple[str, int]


class Recorder(asyncio.DatagramProtocol):
    """One UDP endpoint: sends datagrams, records each it receives with the loop's time."""

    def __init__(self) -> None:
        self.got: list[tuple[float, bytes, Addr]] = []
        """(loop time s, bytes, sender) of each datagram received, in order."""
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.got.append((asyncio.get_running_loop().time(), data, addr))

    def send(self, data: bytes, addr: Addr) -> None:
        assert self.transport is not None
        self.transport.sendto(data, addr)

    def received(self) -> list[bytes]:
        """The bytes of each datagram received, in order."""
        return [data for _, data, _ in self.got]


@dataclass(frozen=True)
class ProxyRig:
    """A started proxy between a vehicle and a GCS endpoint.

    Parameters
    ----------
    proxy : LatencyProxy
    vehicle, gcs : Recorder
        The vehicle (receives the uplink) and the GCS (receives the downlink).
    listen, gcs_side : (host, port)
        The proxy's vehicle-facing and GCS-facing sockets: where each end sends to.
    t_start_s : float
        The loop's time just before the proxy started (its scheduled cut counts from then).
    """

    proxy: LatencyProxy
    vehicle: Recorder
    gcs: Recorder
    listen: Addr
    gcs_side: Addr
    t_start_s: float

    def close(self) -> None:
        self.proxy.close()
        for end in (self.vehicle, self.gcs):
            if end.transport is not None:
                end.transport.close()


async def _recorder(loop: asyncio.AbstractEventLoop) -> tuple[Recorder, Addr]:
    transport, recorder = await loop.create_datagram_endpoint(Recorder, local_addr=(LOCALHOST, 0))
    return recorder, transport.get_extra_info("sockname")[:2]


async def start_proxy_rig(**config: Any) -> ProxyRig:
    """Start ``LatencyProxy(ProxyConfig(listen=(127.0.0.1, 0), vehicle=..., gcs=..., **config))``
    between two new endpoints; call :meth:`ProxyRig.close` when done."""
    loop = asyncio.get_running_loop()
    vehicle, vehicle_addr = await _recorder(loop)
    gcs, gcs_addr = await _recorder(loop)
    proxy = LatencyProxy(
        ProxyConfig(listen=(LOCALHOST, 0), vehicle=vehicle_addr, gcs=gcs_addr, **config)
    )
    t_start_s = loop.time()
    listen, gcs_side = await proxy.start()
    return ProxyRig(proxy, vehicle, gcs, listen, gcs_side, t_start_s)
