"""A latency/jitter/loss proxy between any GCS and any MAVLink vehicle (UDP or TCP).

Topology (two sockets, datagrams forwarded byte for byte, never parsed)::

    vehicle  --(sends to)-->  [listen socket]  --downlink line-->  [gcs socket]  -->  GCS
    vehicle  <--------------  [listen socket]  <--uplink line---  [gcs socket]  <--  GCS

* the *listen* socket is the address the vehicle is told is its GCS
  (e.g. ArduPilot SITL ``--out udp:127.0.0.1:14560``, ``delaygcs sim --gcs
  127.0.0.1:14560``); uplink datagrams leave through it to ``vehicle``
  (or, if not given, to the last address the vehicle sent from);
* the *gcs* socket sends downlink datagrams to ``gcs`` and to every GCS
  peer heard from in the last ``peer_timeout_s``; whatever a GCS sends to it
  becomes uplink.

A vehicle that serves MAVLink over TCP (ArduPilot SITL's ``tcp:127.0.0.1:5760``, a
serial-to-TCP bridge) is reached with ``vehicle_tcp``: the proxy connects to ``vehicle``
as a client instead of listening, cuts the byte stream into frames (each frame is one
downlink datagram to the GCS, so loss drops whole frames as a radio would) and writes the
delayed uplink datagrams to the stream. A connection the vehicle closes (it restarted) is
made again with backoff (:data:`TCP_BACKOFF_S`); uplink released meanwhile is counted in
``up_no_vehicle``.

Delays, jitter, loss, reordering and duplication per direction are
:class:`~vehicle_sim.latency.DelayConfig` on the loop's clock (``loop.time()``).
A link cut (both directions drop everything for ``cut_for_s``) is scheduled
``cut_at_s`` after :meth:`LatencyProxy.start`, or started at once by
:meth:`LatencyProxy.cut_now` (``delaygcs proxy`` does that on SIGUSR1).

With ``signing_key`` set the proxy still forwards every byte untouched (it
never re-signs, so a signed link stays signed end to end, timestamps
included); it only checks each frame it receives with its own
:class:`~vehicle_sim.proxy.SigningAudit` per direction and reports how many
were signed with that key, unsigned or wrongly signed -- so a user can see
that a link really is signed. The audit keeps its own replay state; a
datagram the proxy duplicates is forwarded twice but audited once.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.link.framing import FrameSplitter, split_frames
from gcs.link.signing import KEY_LEN, SignatureVerifier, key_id
from vehicle_sim.fanout import live_destinations, send_each
from vehicle_sim.latency import AsyncDelayLine, DelayConfig, DelayLine

log = logging.getLogger(__name__)

Addr = tuple[str, int]

TCP_BACKOFF_S = (0.25, 4.0)
"""First and largest wait between connection attempts to a TCP vehicle, s (doubling)."""


@dataclass(frozen=True, kw_only=True)
class ProxyConfig:
    """Addresses and the two delay lines of a proxy.

    Attributes
    ----------
    listen : (host, port)
        Vehicle-facing socket (the vehicle sends its telemetry here).
    vehicle : (host, port) or None
        Where uplink goes; None: the last source address seen on ``listen``.
    gcs : (host, port)
        Where downlink goes (plus GCS peers that talked to the gcs socket).
    gcs_bind : (host, port)
        Local address of the GCS-facing socket (port 0: any free port).
    uplink, downlink : DelayConfig
        GCS -> vehicle and vehicle -> GCS.
    seed : int
        Seed of the jitter and loss draws.
    peer_timeout_s : float
        Forget a GCS peer silent this long, s.
    cut_at_s : float or None
        Start a link cut this long after start, s (None: no scheduled cut).
    cut_for_s : float
        Length of a cut, s (>= 0).
    signing_key : bytes or None
        32-byte MAVLink 2 key to *audit* frames with (never to sign); None: no audit.
        Kept out of ``repr``.
    vehicle_tcp : bool
        ``vehicle`` is a TCP server to connect to (module docstring); ``listen`` is then
        not bound.
    """

    listen: Addr
    vehicle: Addr | None
    gcs: Addr
    gcs_bind: Addr = ("127.0.0.1", 0)
    uplink: DelayConfig = field(default_factory=DelayConfig)
    downlink: DelayConfig = field(default_factory=DelayConfig)
    seed: int = 0
    peer_timeout_s: float = 10.0
    cut_at_s: float | None = None
    cut_for_s: float = 5.0
    signing_key: bytes | None = field(default=None, repr=False)
    vehicle_tcp: bool = False

    def __post_init__(self) -> None:
        if self.vehicle_tcp and self.vehicle is None:
            raise ValueError("a TCP vehicle needs its address (vehicle)")
        if self.signing_key is not None and len(self.signing_key) != KEY_LEN:
            raise ValueError(f"signing_key must be {KEY_LEN} bytes")
        if self.cut_at_s is not None and not (0 <= self.cut_at_s < float("inf")):
            raise ValueError(f"cut_at_s must be finite and >= 0, got {self.cut_at_s!r}")
        if not 0 <= self.cut_for_s < float("inf"):
            raise ValueError(f"cut_for_s must be finite and >= 0, got {self.cut_for_s!r}")


@dataclass(kw_only=True)
class ProxyStats:
    """Datagram counters per direction (uplink GCS -> vehicle, downlink vehicle -> GCS).

    Attributes
    ----------
    up_in, down_in : int
        Datagrams received from a GCS and from the vehicle.
    up_out : int
        Uplink datagrams sent on to the vehicle once delayed.
    down_out : int
        Downlink datagrams sent on once delayed, one per GCS destination.
    up_no_vehicle : int
        Uplink datagrams released before any vehicle address was known, or while a TCP
        vehicle was not connected (discarded).
    tcp_connects : int
        Connections made to a TCP vehicle (the first one and every reconnection).
    """

    up_in: int = 0
    up_out: int = 0
    down_in: int = 0
    down_out: int = 0
    up_no_vehicle: int = 0
    tcp_connects: int = 0


class SigningAudit:
    """Counts the MAVLink frames of one direction by signature verdict; changes nothing.

    Parameters
    ----------
    key : bytes
        The 32-byte key the link is expected to be signed with.

    Attributes
    ----------
    counts : dict[str, int]
        ``signed_ok``, ``unsigned``, ``bad_signature``, ``replay``,
        ``stale_timestamp``, ``malformed`` (frames) and ``junk`` (bytes runs
        that are no frame, and incomplete frames at a datagram's end).
    """

    def __init__(self, key: bytes) -> None:
        self._verifier = SignatureVerifier(key)
        self.counts: dict[str, int] = {}

    def audit(self, data: bytes, now_unix_s: float) -> None:
        """Check every frame of one datagram received at Unix time ``now_unix_s``."""
        spans, rest = split_frames(data)
        for start, end, is_frame in spans:
            if is_frame:
                verdict = self._verifier.check(data[start:end], now_unix_s)
                self._count("signed_ok" if verdict == "ok" else verdict)
            else:
                self._count("junk")
        if rest < len(data):
            self._count("junk")

    def _count(self, name: str) -> None:
        self.counts[name] = self.counts.get(name, 0) + 1


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Addr], None]) -> None:
        self._on = on_datagram

    def datagram_received(self, data: bytes, addr: Any) -> None:
        try:
            self._on(bytes(data), (str(addr[0]), int(addr[1])))
        except Exception:
            log.exception("dropping datagram from %s", addr)

    def error_received(self, exc: Exception) -> None:
        log.debug("socket error: %s", exc)


class LatencyProxy:
    """The proxy of :class:`ProxyConfig` on the running asyncio loop."""

    def __init__(self, config: ProxyConfig) -> None:
        self.config = config
        rng_up, rng_down = (
            np.random.default_rng(s) for s in np.random.SeedSequence(config.seed).spawn(2)
        )
        self.uplink: DelayLine[bytes] = DelayLine(config.uplink, rng_up)
        self.downlink: DelayLine[tuple[bytes, tuple[Addr, ...]]] = DelayLine(
            config.downlink, rng_down
        )
        self.stats = ProxyStats()
        self._vehicle_src: Addr | None = None
        self._gcs_peers: dict[Addr, float] = {}
        self._listen_tr: asyncio.DatagramTransport | None = None
        self._gcs_tr: asyncio.DatagramTransport | None = None
        self._up: AsyncDelayLine[bytes] | None = None
        self._down: AsyncDelayLine[tuple[bytes, tuple[Addr, ...]]] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tcp_writer: asyncio.StreamWriter | None = None
        self._tcp_task: asyncio.Task[None] | None = None
        key = config.signing_key
        self.audit_up = None if key is None else SigningAudit(key)
        """Signature audit of GCS -> vehicle datagrams (None: no key given)."""
        self.audit_down = None if key is None else SigningAudit(key)
        """Signature audit of vehicle -> GCS datagrams (None: no key given)."""

    async def start(self) -> tuple[Addr, Addr]:
        """Bind both sockets; returns (listen address, GCS-side address)."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._up = AsyncDelayLine(self.uplink, self._release_up, loop)
        self._down = AsyncDelayLine(self.downlink, self._release_down, loop)
        if not self.config.vehicle_tcp:
            self._listen_tr, _ = await loop.create_datagram_endpoint(
                lambda: _Proto(self._from_vehicle), local_addr=self.config.listen
            )
        try:
            self._gcs_tr, _ = await loop.create_datagram_endpoint(
                lambda: _Proto(self._from_gcs), local_addr=self.config.gcs_bind
            )
        except OSError:
            self.close()
            raise
        if self.config.cut_at_s is not None:
            t0 = loop.time() + self.config.cut_at_s
            for line in (self.uplink, self.downlink):
                line.cut(t0, self.config.cut_for_s)
        b = self._gcs_tr.get_extra_info("sockname")
        gcs_side = (str(b[0]), int(b[1]))
        if self.config.vehicle_tcp:
            assert self.config.vehicle is not None
            self._tcp_task = loop.create_task(self._tcp_run(self.config.vehicle))
            return self.config.vehicle, gcs_side
        assert self._listen_tr is not None
        a = self._listen_tr.get_extra_info("sockname")
        return (str(a[0]), int(a[1])), gcs_side

    async def _tcp_run(self, vehicle: Addr) -> None:
        """Keep a connection to the TCP vehicle: read its frames, reconnect with backoff."""
        wait_s, most_s = TCP_BACKOFF_S
        while True:
            try:
                reader, writer = await asyncio.open_connection(*vehicle)
            except OSError as exc:
                log.debug("tcp vehicle %s:%d: %s", *vehicle, exc)
                await asyncio.sleep(wait_s)
                wait_s = min(2.0 * wait_s, most_s)
                continue
            wait_s = TCP_BACKOFF_S[0]
            self.stats.tcp_connects += 1
            log.info("tcp vehicle %s:%d connected", *vehicle)
            self._tcp_writer = writer
            splitter = FrameSplitter()
            try:
                while data := await reader.read(65536):
                    for chunk, _is_frame in splitter.feed(data):
                        self._from_vehicle(chunk, vehicle)
            except OSError as exc:
                log.info("tcp vehicle %s:%d: %s", *vehicle, exc)
            finally:
                self._tcp_writer = None
                writer.close()
            log.info("tcp vehicle %s:%d closed the connection; reconnecting", *vehicle)
            await asyncio.sleep(wait_s)

    def cut_now(self, duration_s: float | None = None) -> None:
        """Cut both directions from now for ``duration_s`` (default ``cut_for_s``), s."""
        assert self._loop is not None, "start() first"
        d = self.config.cut_for_s if duration_s is None else duration_s
        now = self._loop.time()
        for line in (self.uplink, self.downlink):
            line.cut(now, d)
        log.info("link cut for %.3f s", d)

    def _from_vehicle(self, data: bytes, addr: Addr) -> None:
        self.stats.down_in += 1
        self._vehicle_src = addr
        if self.audit_down is not None:
            self.audit_down.audit(data, time.time())
        assert self._down is not None and self._loop is not None
        dests = live_destinations(
            self.config.gcs, self._gcs_peers, self._loop.time(), self.config.peer_timeout_s
        )
        self._down.push((data, dests))

    def _from_gcs(self, data: bytes, addr: Addr) -> None:
        self.stats.up_in += 1
        if self.audit_up is not None:
            self.audit_up.audit(data, time.time())
        assert self._up is not None and self._loop is not None
        self._gcs_peers[addr] = self._loop.time()
        self._up.push(data)

    def _release_up(self, data: bytes) -> None:
        if self.config.vehicle_tcp:
            writer = self._tcp_writer
            if writer is None or writer.is_closing():
                self.stats.up_no_vehicle += 1
                return
            writer.write(data)
            self.stats.up_out += 1
            return
        dest = self.config.vehicle if self.config.vehicle is not None else self._vehicle_src
        if dest is None or self._listen_tr is None:
            self.stats.up_no_vehicle += 1
            return
        self._listen_tr.sendto(data, dest)
        self.stats.up_out += 1

    def _release_down(self, item: tuple[bytes, tuple[Addr, ...]]) -> None:
        data, dests = item
        if self._gcs_tr is not None:
            self.stats.down_out += send_each(self._gcs_tr, data, dests)

    async def run(self, stop: asyncio.Event) -> None:
        """Forward until ``stop`` is set, then close."""
        if self._loop is None:
            await self.start()
        try:
            await stop.wait()
        finally:
            self.close()

    def close(self) -> None:
        """Close both sockets and drop queued datagrams (idempotent)."""
        for line in (self._up, self._down):
            if line is not None:
                line.close()
        if self._tcp_task is not None:
            self._tcp_task.cancel()
            self._tcp_task = None
        if self._tcp_writer is not None:
            self._tcp_writer.close()
            self._tcp_writer = None
        for tr in (self._listen_tr, self._gcs_tr):
            if tr is not None:
                tr.close()
        self._listen_tr = self._gcs_tr = None

    def report(self) -> dict[str, Any]:
        """Counters, including the delay lines' drops and, with a key, the signing audit."""
        out: dict[str, Any] = {
            **dataclasses.asdict(self.stats),
            "uplink": dataclasses.asdict(self.uplink.stats),
            "downlink": dataclasses.asdict(self.downlink.stats),
        }
        if self.audit_up is not None and self.audit_down is not None:
            assert self.config.signing_key is not None
            out["signing"] = {
                "key_id": key_id(self.config.signing_key),
                "uplink": dict(self.audit_up.counts),
                "downlink": dict(self.audit_down.counts),
            }
        return out
