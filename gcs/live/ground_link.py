"""The GCS's side of its MAVLink links, owned once per process and shared by its missions.

:class:`GroundLink` holds the links (:class:`gcs.link.transport.LinkSet`), one codec
and one vehicle tracker fed by every datagram, and the GCS heartbeat with a TIMESYNC
request at 1 Hz to every vehicle heard (vehicles fail safe without our heartbeat). A
vehicle is asked for a TIMESYNC at once, between those, when it is heard again after
:data:`TIMESYNC_PROBE_GAP_S` of silence (a simulator starved of CPU pauses its clock) and
while the tracker holds a reply that says its clock slipped
(:meth:`gcs.link.tracker.VehicleTracker.clock_suspect`): the mapping of its clock then
follows within round trips, not seconds.
``delaygcs run`` makes one for its mission (:meth:`gcs.live.runner.MissionRunner.run`);
``delaygcs serve`` makes one for the process and flies every mission on it
(``api.service``). Whoever else needs the decoded traffic -- a mission's ADS-B table,
the service's forwarding -- subscribes to it; a mission's ``mission.tlog`` is attached
to the links' tlog for as long as the mission flies.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.codec import Decoded, MavlinkCodec
from gcs.link.events import Heartbeat, TelemetryEvent, Timesync
from gcs.link.tlog import TlogFanout
from gcs.link.tracker import VehicleTracker
from gcs.link.transport import Datagram, Link, LinkSet, open_link

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0
"""GCS HEARTBEAT (and TIMESYNC request) period, s: what autopilots' GCS failsafes expect."""

TIMESYNC_ANSWER_MIN_S = 0.2
"""Least time between two answers to one vehicle's TIMESYNC requests, s (ArduPilot asks every
10 s; a flood of requests claiming a sysid gets no more than this)."""

TIMESYNC_PROBE_GAP_S = 0.25
"""A vehicle heard again after this long without a frame is asked for a TIMESYNC at once, s
(a vehicle that stopped sending may have stopped its clock)."""

TIMESYNC_PROBE_WAIT_S = 1.0
"""How long such a request may go unanswered before the next one is sent, s: one at a time
per vehicle, so a slow link (a round trip of 0.45 s at 150/300 ms) is not flooded with a
request per frame; the answer to one may ask for the next at once (on loopback it comes
within milliseconds)."""

GREET_AFTER_S = 2.0
"""A vehicle heard this long is asked for the :attr:`GroundLink.greet_streams` it does not
send by itself, s (what it streams unasked shows by then; a rate it chose is left alone)."""

VIEW_STREAMS_HZ: tuple[tuple[int, float], ...] = (
    (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0),
    (mavlink2.MAVLINK_MSG_ID_ATTITUDE, 10.0),
    (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
    (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    (mavlink2.MAVLINK_MSG_ID_HOME_POSITION, 0.5),
    (mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1.0),
)
"""What ``delaygcs serve`` asks of a vehicle that does not stream it (msgid, Hz): enough to
show it on ``GET /vehicles`` and the viewer; a mission asks for its own rates."""

Subscriber = Callable[[Datagram, Decoded], None]
"""Called with every datagram received and what the codec decoded of it."""


class GroundLink:
    """Links, codec, tracker and GCS heartbeat of one GCS process (module docstring).

    Parameters
    ----------
    listen : sequence of str
        Link addresses (``udpin:0.0.0.0:14550``, ``tcp:HOST:PORT`` ...).
    clock : callable
        Our clock, Unix s (links, tracker and signing share it).
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key: the codec signs what it packs and accepts only
        telemetry signed with it, the links learn routes only from verified frames.
    greet_streams : sequence of (msgid, Hz), optional
        Streams every vehicle is asked for (SET_MESSAGE_INTERVAL, unacknowledged) once it
        has been heard :data:`GREET_AFTER_S` without sending them, and again after it
        restarts: ``delaygcs serve`` asks so that ``GET /vehicles`` shows any autopilot
        at once (ArduPilot streams nothing on a port until asked). Empty: none.
    """

    def __init__(
        self,
        listen: Sequence[str],
        *,
        clock: Callable[[], float] = time.time,
        signing_key: bytes | None = None,
        greet_streams: Sequence[tuple[int, float]] = (),
    ) -> None:
        self.clock = clock
        self.greet_streams = tuple(greet_streams)
        self._first_heard: dict[int, float] = {}
        self._greeted: set[int] = set()
        self.signing_key = signing_key
        self.codec = MavlinkCodec(signing_key=signing_key, signing_clock=clock)
        self.tracker = VehicleTracker()
        self.tlog = TlogFanout()
        """Where every link logs its traffic; missions attach their ``mission.tlog``."""
        self.links = LinkSet(
            tuple(listen),
            on_datagram=self._receive,
            clock=clock,
            tlog=self.tlog,
            signing_key=signing_key,
        )
        self._subscribers: list[Subscriber] = []
        self._timesync_answered: dict[int, float] = {}
        self._probed: dict[int, tuple[float, int]] = {}  # sysid -> (when, ts1) of the last
        # request out of turn
        self.timesync_probes = 0
        """TIMESYNC requests sent out of turn (after a silence or a suspected slip)."""
        self._heartbeat: asyncio.Task[None] | None = None
        self._streams: dict[int, dict[int, float]] = {}
        """Stream rates asked of each vehicle (msgid -> Hz), asked again after it restarts."""
        self._reboots_seen: dict[int, int] = {}
        self.streams_renewed = 0
        """Times the streams of a restarted vehicle were asked for again."""

    def _receive(self, dg: Datagram) -> None:
        self.feed(dg)

    def feed(self, dg: Datagram) -> Decoded:
        """Decode one received datagram, update the tracker, hand both to the subscribers."""
        dec = self.codec.decode_datagram(
            dg.data, rx_time_s=dg.rx_time_s, peer=dg.addr, framing=dg.split()
        )
        heard_before: dict[int, float | None] = {}  # sysid -> its newest frame before this one
        for ev in dec.events:
            if self._believed(ev, dg):
                heard_before.setdefault(ev.sysid, self.tracker.last_heard(ev.sysid))
                self.tracker.ingest(ev)
            if isinstance(ev, Timesync) and ev.is_request:
                self._answer_timesync(ev)
        for sysid, last in heard_before.items():
            self._probe_clock(sysid, last, dg.rx_time_s)
        for fn in list(self._subscribers):
            try:
                fn(dg, dec)
            except Exception:  # one consumer's bug must not stop the telemetry
                logger.exception("datagram subscriber failed")
        return dec

    def _believed(self, ev: TelemetryEvent, dg: Datagram) -> bool:
        """Whether the tracker takes ``ev``: a vehicle's heartbeat (its mode and armed
        state) only from the sysid's route (:meth:`gcs.link.transport.LinkSet.route_of`),
        which a second sender of that sysid cannot take while the vehicle talks; the
        others are counted (:meth:`gcs.link.tracker.VehicleTracker.off_route`).
        Everything else goes in: positions pass the tracker's reachability gate."""
        if not isinstance(ev, Heartbeat) or ev.is_gcs:
            return True
        route = self.links.route_of(ev.sysid)
        if route is None or route == (dg.link, dg.addr):
            return True
        self.tracker.off_route(ev)
        return False

    def _probe_clock(self, sysid: int, last: float | None, rx_time_s: float) -> None:
        """Ask vehicle ``sysid`` (heard before at ``last``) for a TIMESYNC out of turn when it
        was silent for :data:`TIMESYNC_PROBE_GAP_S` or its clock is suspected to have slipped
        (module notes); only of a vehicle, one request at a time (:data:`TIMESYNC_PROBE_WAIT_S`)."""
        silent = last is not None and rx_time_s - last >= TIMESYNC_PROBE_GAP_S
        if not (silent or self.tracker.clock_suspect(sysid)):
            return
        probed = self._probed.get(sysid)
        if (
            probed is not None
            and rx_time_s - probed[0] < TIMESYNC_PROBE_WAIT_S
            and not self.tracker.timesync_answered(probed[1], sysid)
        ):
            return  # the last one is still on its way
        if sysid not in self.tracker.vehicles():
            return
        data, ts1 = self.codec.timesync_request(self.clock())
        self._probed[sysid] = (rx_time_s, ts1)
        self.tracker.timesync_sent(ts1)
        if self.send(sysid, data):
            self.timesync_probes += 1

    def _answer_timesync(self, ev: Timesync) -> None:
        """Answer a vehicle's TIMESYNC request with our clock, as QGroundControl does (its
        time sync then works against us); at most one answer per vehicle per
        :data:`TIMESYNC_ANSWER_MIN_S`, and none to another ground station."""
        if ev.sysid in self.tracker.other_gcs():
            return
        last = self._timesync_answered.get(ev.sysid)
        if last is not None and ev.rx_time_s - last < TIMESYNC_ANSWER_MIN_S:
            return
        self._timesync_answered[ev.sysid] = ev.rx_time_s
        self.send(ev.sysid, self.codec.timesync_reply(ev.ts1, self.clock()))

    def subscribe(self, fn: Subscriber) -> Callable[[], None]:
        """Call ``fn`` for every datagram from now on; returns the unsubscribe function."""
        self._subscribers.append(fn)

        def unsubscribe() -> None:
            with contextlib.suppress(ValueError):
                self._subscribers.remove(fn)

        return unsubscribe

    async def start(self) -> None:
        """Open the links and start the GCS heartbeat."""
        await self.links.start()
        self._heartbeat = asyncio.create_task(self._heartbeat_loop())

    async def close(self) -> None:
        """Stop the heartbeat and close every link."""
        if self._heartbeat is not None:
            self._heartbeat.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._heartbeat
            self._heartbeat = None
        self.links.close()

    async def _heartbeat_loop(self) -> None:
        while True:
            # to the vehicles (and udpout/TCP peers) only: a stranger that sent one frame
            # claiming some sysid, or another ground station, gets nothing back
            vehicles = self.tracker.vehicles()
            self.links.broadcast(self.codec.heartbeat(), vehicles)
            self.greet(vehicles)
            data, ts1 = self.codec.timesync_request(self.clock())
            self.tracker.timesync_sent(ts1)
            self.links.broadcast(data, vehicles)
            self.renew_streams()
            await asyncio.sleep(HEARTBEAT_PERIOD_S)

    def greet(self, vehicles: Sequence[int]) -> list[int]:
        """Ask each of ``vehicles`` heard :data:`GREET_AFTER_S` for the greet streams it does
        not send yet (once; kept for its restarts); the sysids asked."""
        if not self.greet_streams:
            return []
        now, asked = self.clock(), []
        for sysid in vehicles:
            first = self._first_heard.setdefault(sysid, now)
            if sysid in self._greeted or now - first < GREET_AFTER_S:
                continue
            self._greeted.add(sysid)
            sent = self.tracker.snapshot(sysid, now).rates_hz
            # the tracker counts rates by message name
            missing = [
                (m, hz)
                for m, hz in self.greet_streams
                if mavlink2.mavlink_map[m].msgname not in sent
            ]
            for msgid, hz in missing:
                self.send(sysid, self.codec.set_message_interval(sysid, msgid, hz))
            if missing:
                self.keep_streams(sysid, missing)
                asked.append(sysid)
                logger.info("sysid %d: asked for %d streams it did not send", sysid, len(missing))
        return asked

    def keep_streams(self, sysid: int, streams: Sequence[tuple[int, float]]) -> None:
        """Remember that ``sysid`` was asked for ``streams`` ((msgid, Hz), by
        SET_MESSAGE_INTERVAL): they are asked for again whenever it restarts."""
        self._streams.setdefault(sysid, {}).update(dict(streams))
        self._reboots_seen.setdefault(sysid, self.tracker.reboots(sysid))

    def renew_streams(self) -> int:
        """Ask every vehicle that restarted since (the tracker saw its boot time go back) for
        its kept streams again; an autopilot forgets the rates it was asked for when it boots.
        Unacknowledged (the next restart asks again); returns how many vehicles were asked."""
        asked = 0
        for sysid, streams in self._streams.items():
            reboots = self.tracker.reboots(sysid)
            if reboots <= self._reboots_seen.get(sysid, 0):
                continue
            self._reboots_seen[sysid] = reboots
            for msgid, hz in streams.items():
                self.send(sysid, self.codec.set_message_interval(sysid, msgid, hz))
            logger.info("sysid %d restarted: its %d streams asked for again", sysid, len(streams))
            self.streams_renewed += 1
            asked += 1
        return asked

    def open(self, address: str) -> Link:
        """A new link to ``address`` on this ground link's codec, clock, tlog and key (not
        started, not yet in :attr:`links`: :meth:`add` it once it is open)."""
        return open_link(
            address,
            on_datagram=self._receive,
            clock=self.clock,
            tlog=self.tlog,
            signing_key=self.signing_key,
        )

    def add(self, link: Link) -> None:
        """Use an open link for sending too, and greet its peer with our heartbeat."""
        # LinkSet has no add(): its links tuple is the one place the sends look at
        self.links.links = (*self.links.links, link)
        link.broadcast(self.codec.heartbeat())

    def remove(self, link: Link) -> None:
        """Stop using ``link`` (its owner closes it)."""
        self.links.links = tuple(lk for lk in self.links.links if lk is not link)

    def send(self, sysid: int, data: bytes) -> bool:
        """Send to ``sysid`` where it was heard."""
        return self.links.send(sysid, data)


class OnGroundLink:
    """Base of what flies on a :class:`GroundLink` (a mission runner, the service): the
    ground link's links, codec and tracker as its own attributes."""

    ground: GroundLink
    """The ground link (set by the subclass's ``__init__``)."""

    @property
    def links(self) -> LinkSet:
        """The ground link's links."""
        return self.ground.links

    @property
    def codec(self) -> MavlinkCodec:
        """The ground link's codec."""
        return self.ground.codec

    @property
    def tracker(self) -> VehicleTracker:
        """The ground link's vehicle tracker."""
        return self.ground.tracker
