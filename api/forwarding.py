"""MAVLink forwarding between the vehicles and other ground stations, as a router does.

``delaygcs serve`` is the vehicles' ground station; QGroundControl or MAVProxy may watch
(and command) them through it. Forwarding goes only to ground stations the operator
named (``--forward udpout:HOST:PORT``, :attr:`api.settings.Settings.forward`) or, opted
into (``--forward-learn``), to senders of a ground station's HEARTBEAT (``MAV_TYPE_GCS``)
on the link, at most :attr:`ForwardPolicy.max_learnt` of them, each forgotten when it has
not sent one for :attr:`ForwardPolicy.learnt_timeout_s`. Anyone else -- a sender of one
CRC-valid frame, of garbage -- gets nothing back: the service port is no reflector.

What learnt peers receive together is bounded by what the vehicles send: every vehicle
datagram adds its size to a byte budget that each copy to a learnt peer spends (one peer
gets every datagram; several share them, served first in turn). Named stations get every datagram.

With signing on, only frames whose signature checked out are forwarded (untouched: a
ground station with the key signs its own), and only a signed GCS HEARTBEAT makes a
learnt peer. Forwarded traffic does not go into the missions' tlogs (they hold what the
GCS itself sent and received). The sends are queued (:attr:`ForwardPolicy.queue_size`)
and made by :meth:`Forwarder.run`, so forwarding never delays the datagram callback the
control loop shares; a full queue drops the copy and counts it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Iterable
from dataclasses import dataclass, field

from gcs.link.framing import is_gcs_heartbeat, verified_sysids
from gcs.link.transport import Addr, Datagram, Link, UdpLink

logger = logging.getLogger(__name__)

_BUDGET_MAX = 262144
"""Most vehicle bytes saved up for learnt peers (so a peer joining late gets no burst)."""


@dataclass(frozen=True, kw_only=True)
class ForwardPolicy:
    """Where forwarding goes (module docstring)."""

    named: tuple[Addr, ...] = ()
    """Ground stations the operator named (host, port): every vehicle datagram goes to each,
    and what they send goes to the vehicles."""
    learn: bool = False
    """Also forward to senders of a GCS HEARTBEAT on a link (opt-in)."""
    max_learnt: int = 4
    learnt_timeout_s: float = 5.0
    """A learnt peer silent (no GCS HEARTBEAT) this long is forgotten, s."""
    queue_size: int = 512

    def __post_init__(self) -> None:
        if self.max_learnt < 0 or self.queue_size < 1 or not self.learnt_timeout_s > 0:
            raise ValueError("ForwardPolicy: max_learnt >= 0, queue_size >= 1, timeout > 0")


@dataclass
class ForwardCounters:
    """What forwarding did (``GET /health``-style counters)."""

    to_ground: int = 0
    """Copies of vehicle datagrams sent to ground stations."""
    to_vehicles: int = 0
    """Copies of ground-station datagrams sent to vehicles."""
    dropped_queue_full: int = 0
    dropped_budget: int = 0
    """Copies to learnt peers not sent: the vehicles' bytes were spent."""
    dropped_unverified: int = 0
    """Frames not forwarded because their signature did not check out (signing on)."""
    refused_learn: int = 0
    """GCS HEARTBEATs of new peers not learnt: :attr:`ForwardPolicy.max_learnt` reached."""
    ignored: int = 0
    """Datagrams from neither a vehicle nor a known ground station."""


@dataclass
class _Learnt:
    last_heartbeat_s: float


@dataclass
class Forwarder:
    """The forwarding decisions and the queue of sends (module docstring).

    ``signing``: whether the service verifies signatures (then only verified frames go).
    """

    policy: ForwardPolicy
    signing: bool = False
    counters: ForwardCounters = field(default_factory=ForwardCounters)
    _learnt: dict[tuple[str, Addr], _Learnt] = field(default_factory=dict)
    _budget: int = 0
    _turn: int = 0
    _queue: asyncio.Queue[tuple[Link, Addr, bytes]] | None = None

    def learnt_peers(self) -> list[tuple[str, Addr]]:
        """(link, address) of the learnt ground stations."""
        return list(self._learnt)

    def offer(
        self,
        dg: Datagram,
        verified_frames: tuple[bytes, ...],
        links: Iterable[Link],
        ground_sysids: Iterable[int],
    ) -> None:
        """Decide where ``dg`` goes and queue the copies.

        ``links``: the service's links (the datagram's is found by name); ``ground_sysids``:
        system ids of other ground stations (not vehicles, though they have routes).
        """
        links = tuple(links)
        link = next((lk for lk in links if str(lk.address) == dg.link), None)
        if link is None:
            return
        data = dg.data
        if self.signing:
            data = b"".join(verified_frames)
            self.counters.dropped_unverified += dg.split().n_frames - len(verified_frames)
            if not data:
                return
        gcs = set(ground_sysids)
        vehicle_addrs = {a for s, a in link.routes.items() if s not in gcs}
        now = dg.rx_time_s
        self._expire(now)
        if dg.addr in vehicle_addrs:
            self._budget = min(self._budget + len(data), _BUDGET_MAX)
            self._vehicle_datagram(link, links, data)
            return
        named = dg.addr in self.policy.named and _is_udp(link)
        heartbeat = self.policy.learn and any(is_gcs_heartbeat(f) for f in dg.split().frames(data))
        key = (dg.link, dg.addr)
        if heartbeat and not named:
            if key in self._learnt:
                self._learnt[key].last_heartbeat_s = now
            elif len(self._learnt) < self.policy.max_learnt:
                self._learnt[key] = _Learnt(now)
                logger.info("forwarding to ground station %s:%d on %s", *dg.addr, dg.link)
            else:
                self.counters.refused_learn += 1
        if not (named or key in self._learnt):
            self.counters.ignored += 1
            return
        # a ground station's frames, CRC-valid only (no garbage relayed to the vehicles)
        if not verified_sysids(data, own_sysid=-1, framing=None if self.signing else dg.split()):
            return
        for lk in links:
            for addr in {a for s, a in lk.routes.items() if s not in gcs}:
                self._queue_send(lk, addr, data, to_vehicle=True)

    def _vehicle_datagram(self, link: Link, links: tuple[Link, ...], data: bytes) -> None:
        if self.policy.named:
            out = next((lk for lk in links if _is_udp(lk) and lk.address.listening), None)
            if out is not None:
                for addr in self.policy.named:
                    self._queue_send(out, addr, data, to_vehicle=False)
        peers = [key for key in self._learnt if key[0] == str(link.address)]
        if not peers:
            return
        self._turn = (self._turn + 1) % len(peers)  # who is served first: each in turn
        for _, addr in peers[self._turn :] + peers[: self._turn]:
            if self._budget < len(data):
                self.counters.dropped_budget += 1
                continue
            self._budget -= len(data)
            self._queue_send(link, addr, data, to_vehicle=False)

    def _expire(self, now_s: float) -> None:
        cutoff = now_s - self.policy.learnt_timeout_s
        for key in [k for k, v in self._learnt.items() if v.last_heartbeat_s < cutoff]:
            del self._learnt[key]

    def _queue_send(self, link: Link, addr: Addr, data: bytes, *, to_vehicle: bool) -> None:
        if self._queue is None:
            self._queue = asyncio.Queue(maxsize=self.policy.queue_size)
        try:
            self._queue.put_nowait((link, addr, data))
        except asyncio.QueueFull:
            self.counters.dropped_queue_full += 1
            return
        if to_vehicle:
            self.counters.to_vehicles += 1
        else:
            self.counters.to_ground += 1

    async def run(self) -> None:
        """Make the queued sends, until cancelled."""
        if self._queue is None:
            self._queue = asyncio.Queue(maxsize=self.policy.queue_size)
        queue = self._queue
        while True:
            link, addr, data = await queue.get()
            with contextlib.suppress(OSError, RuntimeError):
                _send_unlogged(link, addr, data)


def _is_udp(link: Link) -> bool:
    return link.address.is_udp


def _send_unlogged(link: Link, addr: Addr, data: bytes) -> None:
    """Send without the tlog: forwarded traffic is not the mission's."""
    if isinstance(link, UdpLink):
        link.send_to(addr, data, log=False)
        return
    sysids = [s for s, a in link.routes.items() if a == addr]
    for sysid in sysids[:1]:
        link.send(sysid, data, log=False)
