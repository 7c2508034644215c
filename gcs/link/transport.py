"""asyncio transports that only move MAVLink bytes: UDP datagrams and TCP streams.

The transport decodes nothing; it hands every datagram to a callback (or a
queue) as a :class:`Datagram` with its source address and receive time, and
sends bytes to a vehicle by system id. Several vehicles share one socket
(the GCS listens on 0.0.0.0:14550 by default): the sysid -> address map is
learned from received frames whose CRC checks out
(:func:`gcs.link.framing.verified_sysids`), so each vehicle is answered at its
own source address and a garbage datagram cannot steal a route. A route is sticky:
it moves to another sender only once its own has been silent for :data:`ROUTE_HOLD_S`
(a second process claiming a vehicle's sysid does not take its traffic while the
vehicle talks), and it is forgotten after :data:`ROUTE_EXPIRY_S` of silence (no more
heartbeats to an address that once claimed a sysid). A TCP link
splits its byte stream into frames (:class:`gcs.link.framing.FrameSplitter`)
and delivers each frame as one :class:`Datagram`, so the rest of the GCS
treats both the same. :class:`LinkSet` runs several links at once (one GCS
on several ``--listen`` addresses). With a ``signing_key`` a route is learned
only from frames whose MAVLink 2 signature checks out (each link keeps its own
:class:`gcs.link.signing.SignatureVerifier`), so a process that cannot sign
cannot redirect a vehicle's traffic to itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, TypedDict, Unpack

from gcs.link.address import DEFAULT_LISTEN, LinkAddress, parse_address
from gcs.link.framing import GCS_SYSID, FrameSplitter, Framing, verified_sysids
from gcs.link.signing import SignatureVerifier
from gcs.link.tlog import TlogSink

logger = logging.getLogger(__name__)

Addr = tuple[str, int]

ROUTE_HOLD_S = 2.0
"""A route moves to a new sender of its sysid only after this long without a frame from
its current one, s (a vehicle's telemetry comes at 1-50 Hz; a restart takes longer)."""
ROUTE_EXPIRY_S = 30.0
"""A route is forgotten after this long without a frame of its sysid, s."""


@dataclass(frozen=True, kw_only=True, slots=True)
class Datagram:
    """Bytes received on a link.

    Attributes
    ----------
    data : bytes
        One UDP datagram, or one frame (or garbage run) cut from a TCP stream.
    addr : (host, port)
        Where it came from.
    rx_time_s : float
        Our receive time (Unix s, from the link's clock).
    link : str
        The link address it arrived on (``str(LinkAddress)``).
    framing : Framing, optional
        Its frames, cut once on receipt (:meth:`split`).
    """

    data: bytes
    addr: Addr
    rx_time_s: float
    link: str
    framing: Framing | None = None

    def split(self) -> Framing:
        """Its frames: as the transport cut them, or cut now (a datagram made elsewhere)."""
        return self.framing if self.framing is not None else Framing.of(self.data)


DatagramHandler = Callable[[Datagram], None]


@dataclass(frozen=True, kw_only=True, slots=True)
class LinkStats:
    """Byte movers' counters."""

    rx_datagrams: int
    rx_bytes: int
    rx_dropped: int
    tx_datagrams: int
    tx_bytes: int
    tx_unroutable: int
    tx_errors: int
    reconnects: int = 0
    """TCP client links: connections re-established after the server dropped one."""
    route_holds: int = 0
    """Frames of a sysid from a sender other than its route while the route was alive
    (the route stayed: :data:`ROUTE_HOLD_S`)."""
    routes_expired: int = 0
    """Routes forgotten after :data:`ROUTE_EXPIRY_S` of silence."""


class _Link:
    """What UDP and TCP links share: routes, delivery, counters, the tlog.

    Parameters as :class:`UdpLink`; a subclass sets up its own socket state in
    :meth:`_init_socket_state`.
    """

    _UDP: ClassVar[bool]
    """Whether the link takes ``udpin``/``udpout`` addresses (else ``tcp``/``tcpin``)."""

    def __init__(
        self,
        address: LinkAddress,
        *,
        on_datagram: DatagramHandler | None = None,
        clock: Callable[[], float] = time.time,
        tlog: TlogSink | None = None,
        own_sysid: int = GCS_SYSID,
        queue_size: int = 65536,
        signing_key: bytes | None = None,
    ) -> None:
        if address.is_udp != self._UDP:
            kind = "udp" if self._UDP else "tcp"
            raise ValueError(f"{type(self).__name__} needs a {kind} address, got {address}")
        self.address = address
        self._verifier = None if signing_key is None else SignatureVerifier(signing_key)
        self._name = str(address)
        self._clock = clock
        self._tlog = tlog
        self._own_sysid = own_sysid
        self._on_datagram = on_datagram
        self._queue: asyncio.Queue[Datagram] = asyncio.Queue(maxsize=queue_size)
        self._routes: dict[int, Addr] = {}
        self._route_heard: dict[int, float] = {}  # sysid -> newest frame from its route
        self._route_holds = 0
        self._routes_expired = 0
        self._rx_datagrams = 0
        self._rx_bytes = 0
        self._rx_dropped = 0
        self._tx_datagrams = 0
        self._tx_bytes = 0
        self._tx_unroutable = 0
        self._tx_errors = 0
        self._reconnects = 0
        self._init_socket_state()

    def _init_socket_state(self) -> None:
        """Set the subclass's socket state (not yet started)."""
        raise NotImplementedError

    # routes
    @property
    def routes(self) -> dict[int, Addr]:
        """A copy of the learned sysid -> source address map (routes expire at the
        heartbeat's :meth:`broadcast`, not here: this is read per forwarded datagram)."""
        return dict(self._routes)

    def route(self, sysid: int) -> Addr | None:
        """Where ``sysid`` is heard (None: no route)."""
        return self._routes.get(sysid)

    def route_alive(self, sysid: int) -> bool:
        """``sysid``'s route carried a frame within :data:`ROUTE_HOLD_S`."""
        heard = self._route_heard.get(sysid)
        return heard is not None and self._clock() - heard <= ROUTE_HOLD_S

    def _learn_route(self, sysid: int, addr: Addr, rx_time_s: float) -> None:
        """A verified frame of ``sysid`` from ``addr``: the route, unless another sender
        holds it and was heard within :data:`ROUTE_HOLD_S`."""
        current = self._routes.get(sysid)
        if current is not None and current != addr:
            if rx_time_s - self._route_heard[sysid] <= ROUTE_HOLD_S:
                self._route_holds += 1
                return
        self._routes[sysid] = addr
        self._route_heard[sysid] = rx_time_s

    def _expire_routes(self) -> None:
        now = self._clock()
        for sysid in [s for s, t in self._route_heard.items() if now - t > ROUTE_EXPIRY_S]:
            self._drop_route(sysid)
            self._routes_expired += 1

    def forget_route(self, sysid: int) -> None:
        """Drop ``sysid``'s route (learnt again from its next frame)."""
        self._drop_route(sysid)

    def _drop_route(self, sysid: int) -> None:
        self._routes.pop(sysid, None)
        self._route_heard.pop(sysid, None)

    def stats(self) -> LinkStats:
        """A snapshot of the counters."""
        return LinkStats(
            rx_datagrams=self._rx_datagrams,
            rx_bytes=self._rx_bytes,
            rx_dropped=self._rx_dropped,
            tx_datagrams=self._tx_datagrams,
            tx_bytes=self._tx_bytes,
            tx_unroutable=self._tx_unroutable,
            tx_errors=self._tx_errors,
            reconnects=self._reconnects,
            route_holds=self._route_holds,
            routes_expired=self._routes_expired,
        )

    async def recv(self) -> Datagram:
        """The next received datagram (only when no ``on_datagram`` callback is set)."""
        return await self._queue.get()

    def _deliver(self, data: bytes, addr: Addr, rx_time_s: float, framing: Framing) -> None:
        """Hand on one received datagram, cut into frames once (``framing``)."""
        self._rx_datagrams += 1
        self._rx_bytes += len(data)
        if framing.n_frames:
            sysids = verified_sysids(
                data,
                own_sysid=self._own_sysid,
                verifier=self._verifier,
                now_unix_s=rx_time_s,
                framing=framing,
            )
            for sysid in sysids:
                self._learn_route(sysid, addr, rx_time_s)
        if self._tlog is not None:
            self._log(data, rx_time_s, framing)
        dg = Datagram(data=data, addr=addr, rx_time_s=rx_time_s, link=self._name, framing=framing)
        if self._on_datagram is not None:
            try:
                self._on_datagram(dg)
            except Exception:  # a consumer bug must not kill the socket
                logger.exception("datagram handler failed on %s", self._name)
            return
        try:
            self._queue.put_nowait(dg)
        except asyncio.QueueFull:
            self._rx_dropped += 1

    def _log(self, data: bytes, t_s: float, framing: Framing | None = None) -> None:
        assert self._tlog is not None
        try:
            self._tlog.write(data, t_s, framing)
        except (OSError, ValueError):
            logger.exception("tlog write failed on %s", self._name)

    def _sent(self, data: bytes, log: bool = True) -> None:
        self._tx_datagrams += 1
        self._tx_bytes += len(data)
        if log and self._tlog is not None:
            self._log(data, self._clock())


class UdpLink(_Link, asyncio.DatagramProtocol):
    """One UDP socket: ``udpin`` (bind and listen) or ``udpout`` (send to a fixed peer).

    Parameters
    ----------
    address : LinkAddress
        Where to listen (``udpin``; port 0 picks a free port, see
        :attr:`local_address`) or whom to talk to (``udpout``).
    on_datagram : callable, optional
        Called with each :class:`Datagram` in the event loop; without it,
        datagrams queue up for :meth:`recv` (``queue_size``; overflow is
        dropped and counted).
    clock : callable
        Our clock (Unix s), stamped on every received datagram.
    tlog : TlogWriter, optional
        Every datagram in and out is logged to it.
    signing_key : bytes, optional
        Learn routes only from frames signed with this 32-byte key.
    """

    _UDP = True

    def _init_socket_state(self) -> None:
        self._transport: asyncio.DatagramTransport | None = None
        self._remote: Addr | None = None

    async def start(self) -> None:
        """Open the socket."""
        loop = asyncio.get_running_loop()
        a = self.address
        if a.listening:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: self, local_addr=(a.host, a.port)
            )
        else:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: self, remote_addr=(a.host, a.port)
            )
            self._remote = (a.host, a.port)
        self._transport = transport

    @property
    def local_address(self) -> Addr:
        """The bound (host, port), e.g. to learn the port chosen for port 0."""
        if self._transport is None:
            raise RuntimeError("link not started")
        sock = self._transport.get_extra_info("sockname")
        return (str(sock[0]), int(sock[1]))

    # asyncio.DatagramProtocol
    def datagram_received(self, data: bytes, addr: Any) -> None:
        self._deliver(data, (str(addr[0]), int(addr[1])), self._clock(), Framing.of(data))

    def error_received(self, exc: Exception) -> None:
        # e.g. ICMP port unreachable after sending to a vehicle that went away
        self._tx_errors += 1
        logger.debug("udp error on %s: %s", self._name, exc)

    def send(self, sysid: int, data: bytes) -> bool:
        """Send ``data`` to the address ``sysid`` was last heard from; False if unknown."""
        addr = self._routes.get(sysid, self._remote)
        if addr is None or self._transport is None:
            self._tx_unroutable += 1
            return False
        self._sendto(data, addr)
        return True

    def send_to(self, addr: Addr, data: bytes, *, log: bool = True) -> None:
        """Send ``data`` to an explicit address (e.g. before any packet was received);
        ``log=False`` keeps it out of the tlog (forwarded traffic)."""
        self._sendto(data, addr, log=log)

    def broadcast(self, data: bytes, sysids: Collection[int] | None = None) -> int:
        """Send ``data`` once to every distinct known address (``sysids``: the routes of
        those only) and to the ``udpout`` peer; return how many."""
        self._expire_routes()
        if sysids is None:
            targets = set(self._routes.values())
        else:
            targets = {a for s in sysids if (a := self._routes.get(s)) is not None}
        if self._remote is not None:
            targets.add(self._remote)
        for addr in targets:
            self._sendto(data, addr)
        return len(targets)

    def _sendto(self, data: bytes, addr: Addr, *, log: bool = True) -> None:
        if self._transport is None:
            raise RuntimeError("link not started")
        if self._remote is not None:
            self._transport.sendto(data)  # connected socket: the kernel knows the peer
        else:
            self._transport.sendto(data, addr)
        self._sent(data, log)

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class TcpLink(_Link):
    """A TCP link: ``tcp`` connects to a server (ArduPilot SITL tcp:5760), ``tcpin`` listens.

    The byte stream of each connection is cut into frames; each frame (or a
    run of garbage bytes) is delivered as one :class:`Datagram`, with the
    connection's peer address as ``addr``. Parameters as :class:`UdpLink`.

    A ``tcp`` client whose connection the server drops (an autopilot that restarts,
    a serial bridge that resets) connects again by itself, after
    :data:`RECONNECT_BACKOFF_S` doubling from its first value up to its last, until
    :meth:`close`; the first connection of :meth:`start` is not retried (a wrong
    address is an error to report). Routes learned on the old connection are
    dropped with it, so nothing is sent into a dead socket meanwhile.
    """

    _UDP = False
    RECONNECT_BACKOFF_S: ClassVar[tuple[float, float]] = (0.25, 4.0)
    """First and largest wait between reconnection attempts, s."""

    def _init_socket_state(self) -> None:
        self._server: asyncio.Server | None = None
        self._writers: dict[Addr, asyncio.StreamWriter] = {}
        self._tasks: set[asyncio.Task[None]] = set()
        self._closed = False

    async def start(self) -> None:
        """Connect (``tcp``) or start listening (``tcpin``)."""
        a = self.address
        self._closed = False
        if a.listening:
            self._server = await asyncio.start_server(self._serve, a.host, a.port)
        else:
            reader, writer = await asyncio.open_connection(a.host, a.port)
            self._spawn(reader, writer)

    async def _reconnect(self) -> None:
        """Connect again to a ``tcp`` server that dropped us, with backoff, until closed."""
        a = self.address
        wait_s, most_s = self.RECONNECT_BACKOFF_S
        while not self._closed:
            await asyncio.sleep(wait_s)
            try:
                reader, writer = await asyncio.open_connection(a.host, a.port)
            except (ConnectionError, OSError) as exc:
                logger.debug("tcp %s: reconnect failed: %s", self._name, exc)
                wait_s = min(2.0 * wait_s, most_s)
                continue
            if self._closed:
                writer.close()
                return
            self._reconnects += 1
            logger.info("tcp %s: connected again", self._name)
            self._spawn(reader, writer)
            return

    @property
    def local_address(self) -> Addr:
        """The listening (host, port) of a ``tcpin`` link."""
        if self._server is None or not self._server.sockets:
            raise RuntimeError("not listening")
        sock = self._server.sockets[0].getsockname()
        return (str(sock[0]), int(sock[1]))

    @property
    def connected(self) -> list[Addr]:
        """Peer addresses of the open connections."""
        return list(self._writers)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._spawn(reader, writer)

    def _spawn(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        addr: Addr = (str(peer[0]), int(peer[1]))
        self._writers[addr] = writer
        task = asyncio.get_running_loop().create_task(self._read_loop(reader, writer, addr))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _read_loop(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, addr: Addr
    ) -> None:
        splitter = FrameSplitter()
        try:
            while True:
                data = await reader.read(65536)
                if not data:
                    break
                rx = self._clock()
                for chunk, is_frame in splitter.feed(data):
                    self._deliver(chunk, addr, rx, Framing.single(len(chunk), is_frame=is_frame))
        except (ConnectionError, OSError) as exc:
            logger.info("tcp connection %s on %s closed: %s", addr, self._name, exc)
        finally:
            self._writers.pop(addr, None)
            for sysid in [s for s, a in self._routes.items() if a == addr]:
                self._drop_route(sysid)
            writer.close()
            if not self.address.listening and not self._closed:
                task = asyncio.get_running_loop().create_task(self._reconnect())
                self._tasks.add(task)
                task.add_done_callback(self._tasks.discard)

    def send(self, sysid: int, data: bytes, *, log: bool = True) -> bool:
        """Write ``data`` to the connection ``sysid`` was heard on; False if unknown
        (``log=False``: not into the tlog)."""
        addr = self._routes.get(sysid)
        if addr is None and len(self._writers) == 1 and not self.address.listening:
            addr = next(iter(self._writers))  # a client link has one peer: the server
        writer = None if addr is None else self._writers.get(addr)
        if writer is None:
            self._tx_unroutable += 1
            return False
        self._write(writer, data, log)
        return True

    def broadcast(self, data: bytes, sysids: Collection[int] | None = None) -> int:
        """Write ``data`` to every open connection (a connection is a peer that dialled
        or was dialled: ``sysids`` does not narrow it); return how many."""
        self._expire_routes()
        writers = list(self._writers.values())
        for w in writers:
            self._write(w, data)
        return len(writers)

    def _write(self, writer: asyncio.StreamWriter, data: bytes, log: bool = True) -> None:
        try:
            writer.write(data)
        except (ConnectionError, OSError, RuntimeError):
            self._tx_errors += 1
            return
        self._sent(data, log)

    def close(self) -> None:
        """Close the server and every connection, stop reconnecting (idempotent)."""
        self._closed = True
        if self._server is not None:
            self._server.close()
            self._server = None
        for task in list(self._tasks):
            task.cancel()
        for w in list(self._writers.values()):
            w.close()
        self._writers.clear()


Link = UdpLink | TcpLink


class SocketOptions(TypedDict, total=False):
    """What every link of a :class:`LinkSet` shares (:class:`UdpLink`'s parameters)."""

    clock: Callable[[], float]
    tlog: TlogSink | None
    own_sysid: int
    signing_key: bytes | None


class LinkOptions(SocketOptions, total=False):
    """The keyword options of a link (:class:`UdpLink`'s parameters), for :func:`open_link`."""

    on_datagram: DatagramHandler | None
    queue_size: int


def open_link(address: LinkAddress | str, **options: Unpack[LinkOptions]) -> Link:
    """A (not yet started) :class:`UdpLink` or :class:`TcpLink` for ``address``, with the
    link's ``options`` (:class:`LinkOptions`; defaults as the link's)."""
    addr = parse_address(address) if isinstance(address, str) else address
    cls = UdpLink if addr.is_udp else TcpLink
    return cls(addr, **options)


class LinkSet:
    """Several links used as one: receive from all, send to a vehicle where it was heard.

    Parameters
    ----------
    addresses : sequence of LinkAddress or str
        Default: the single ``udpin:0.0.0.0:14550``.
    on_datagram, clock, tlog, own_sysid, queue_size, signing_key
        As :class:`UdpLink`; without ``on_datagram`` the datagrams of every
        link arrive in one queue read by :meth:`recv`.
    """

    def __init__(
        self,
        addresses: Sequence[LinkAddress | str] = (DEFAULT_LISTEN,),
        *,
        on_datagram: DatagramHandler | None = None,
        queue_size: int = 65536,
        **options: Unpack[SocketOptions],
    ) -> None:
        if not addresses:
            raise ValueError("a LinkSet needs at least one address")
        self._on_datagram = on_datagram
        self._queue: asyncio.Queue[Datagram] = asyncio.Queue(maxsize=queue_size)
        self.dropped = 0
        self.links: tuple[Link, ...] = tuple(
            open_link(a, on_datagram=self._deliver, **options) for a in addresses
        )

    def _deliver(self, dg: Datagram) -> None:
        if self._on_datagram is not None:
            self._on_datagram(dg)
            return
        try:
            self._queue.put_nowait(dg)
        except asyncio.QueueFull:
            self.dropped += 1

    async def start(self) -> None:
        """Start every link; on failure close those already started and re-raise."""
        started: list[Link] = []
        try:
            for link in self.links:
                await link.start()
                started.append(link)
        except BaseException:
            for link in started:
                link.close()
            raise

    async def recv(self) -> Datagram:
        """The next datagram from any link (only without ``on_datagram``)."""
        return await self._queue.get()

    def send(self, sysid: int, data: bytes) -> bool:
        """Send to ``sysid`` on its route (:meth:`route_of`)."""
        found = self._route_link(sysid)
        return found is not None and found.send(sysid, data)

    def _route_link(self, sysid: int) -> Link | None:
        """The first link whose route to ``sysid`` is alive, else the first with one."""
        fallback: Link | None = None
        for link in self.links:
            if link.route(sysid) is None:
                continue
            if link.route_alive(sysid):
                return link
            if fallback is None:
                fallback = link
        return fallback

    def route_of(self, sysid: int) -> tuple[str, Addr] | None:
        """(link address, peer address) that ``sysid`` is sent to and believed from: the
        first link whose route to it carried a frame within :data:`ROUTE_HOLD_S`, else
        the first that has one; None without a route."""
        link = self._route_link(sysid)
        addr = None if link is None else link.route(sysid)
        return None if link is None or addr is None else (str(link.address), addr)

    def broadcast(self, data: bytes, sysids: Collection[int] | None = None) -> int:
        """Send on every link to every known peer (``sysids``: of those only, on UDP);
        return how many sends."""
        return sum(link.broadcast(data, sysids) for link in self.links)

    def routes(self) -> dict[int, tuple[str, Addr]]:
        """sysid -> (link address, peer address) over all links."""
        out: dict[int, tuple[str, Addr]] = {}
        for link in self.links:
            for sysid, addr in link.routes.items():
                out.setdefault(sysid, (str(link.address), addr))
        return out

    def close(self) -> None:
        """Close every link."""
        for link in self.links:
            link.close()

    async def __aenter__(self) -> LinkSet:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        self.close()
        with contextlib.suppress(Exception):
            await asyncio.sleep(0)  # let transports finish closing
