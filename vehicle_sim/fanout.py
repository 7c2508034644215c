"""Downlink fan-out of the simulator's sockets: who hears a datagram, and sending it to them.

A simulated vehicle (:class:`vehicle_sim.runner.SimVehicle`) and the latency proxy
(:class:`vehicle_sim.proxy.LatencyProxy`) send each downlink datagram to a fixed GCS
address and to every peer heard from recently, as PX4 and ArduPilot answer a GCS at
its source address. The destinations are taken when the datagram enters the delay
line; the sends happen when it leaves.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterable

Addr = tuple[str, int]


def live_destinations(
    fixed: Addr | None, peers: dict[Addr, float], now_s: float, timeout_s: float
) -> tuple[Addr, ...]:
    """``fixed`` (if given), then each peer heard within ``timeout_s`` of ``now_s``, once.

    Parameters
    ----------
    fixed : (host, port) or None
        The configured GCS address, always first.
    peers : dict of (host, port) to float
        Peer -> time it was last heard (same clock as ``now_s``, s); peers silent
        for longer than ``timeout_s`` are removed from it.
    now_s, timeout_s : float
        Current time and the silence after which a peer is forgotten, s.
    """
    dests: list[Addr] = [] if fixed is None else [fixed]
    for addr, seen in list(peers.items()):
        if now_s - seen > timeout_s:
            del peers[addr]
        elif addr not in dests:
            dests.append(addr)
    return tuple(dests)


def send_each(transport: asyncio.DatagramTransport, data: bytes, dests: Iterable[Addr]) -> int:
    """Send ``data`` to each address of ``dests``; return how many datagrams were sent."""
    n = 0
    for addr in dests:
        transport.sendto(data, addr)
        n += 1
    return n
