"""Sans-I/O MAVLink codec: datagram bytes -> typed events, commands -> bytes.

No sockets, clocks or files here: the caller passes the bytes, its receive
time and the source address, and gets back frozen events and counted
rejections (see :mod:`gcs.link.events`). The invariant, checked by a fuzz test,
is the h11 one adapted to a lossy link: every input byte either belongs to a
frame that became an event, or is accounted for by a :class:`Rejection` with a
reason -- nothing raises and nothing absurd gets through.

How a datagram is decoded
-------------------------
1. :func:`gcs.link.framing.split_frames` cuts the bytes at MAVLink frame boundaries (once per
   received datagram, in the transport: :class:`gcs.link.framing.Framing`), exactly
   as pymavlink's parser does (v1 magic 0xFE: ``len + 8`` bytes; v2 magic 0xFD:
   ``len + 12`` bytes, ``+ 13`` if signed); bytes before a magic byte are
   ``bad_prefix``, a frame cut off by the end of the datagram is ``truncated``.
   (UDP datagrams carry whole frames, so a partial frame is never carried into
   the next datagram; :meth:`MavlinkCodec.decode_stream` keeps it, for TCP.)
2. Each complete frame goes to the peer's own pymavlink ``MAVLink`` object
   (``robust_parsing=True``; one per source address, because pymavlink keeps
   parser and signing state), which checks the CRC (with CRC_EXTRA), the
   signature and the incompat flags, or returns ``BAD_DATA``/``UNKNOWN_<id>``.
3. A fast path decodes the hot telemetry types (HEARTBEAT, ATTITUDE,
   LOCAL_POSITION_NED, GLOBAL_POSITION_INT, POSITION_TARGET_LOCAL_NED,
   SYSTEM_TIME, TIMESYNC) of unsigned frames with ``struct``, using
   pymavlink's own message metadata (wire format, field order, CRC_EXTRA) and
   its CRC function; everything else, and every signed frame, goes through
   pymavlink. Both paths feed the same event builders, and a test checks that
   they give identical events.
4. The header's system id must not be 0 and not our own (255 by default: a
   vehicle never uses it, so a packet claiming it is spoofed or looped back),
   and the event's constructor validates the values (finite positions,
   latitude in range ...); failures become ``sysid_zero``,
   ``spoofed_own_sysid`` and ``invalid_value`` rejections.

Signing (MAVLink 2 message signing, https://mavlink.io/en/guide/message_signing.html)
------------------------------------------------------------------------------------
A codec made with ``signing_key`` accepts only frames signed with that key:
each complete frame of a known message type must first pass its CRC
(``bad_crc`` otherwise), then :meth:`gcs.link.signing.SignatureVerifier.check`
(``unsigned``, ``bad_signature``, ``replay`` or ``stale_timestamp``
otherwise, attributed to the header's sysid in :meth:`MavlinkCodec.rejected_by_sysid`
and :meth:`MavlinkCodec.signing_status`); only then is it decoded as above
(the fast path takes verified signed frames too: their payload ends 13 bytes
earlier). There is no "accept unsigned" exception, not even for RADIO_STATUS
or HEARTBEAT: a GCS with a key trusts nothing it cannot authenticate. ADS-B
traffic relayed by a vehicle arrives inside that vehicle's signed frames.
Everything the codec packs is signed (MAVLink 1 cannot be, so
``force_mavlink1`` is refused), its timestamp moved up to the clock at each
frame (:func:`gcs.link.signing.advance_outgoing`).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.builders import BUILDERS, FAST_TYPES, Builder, build_other
from gcs.link.commands import CommandEncoder
from gcs.link.events import Rejection, TelemetryEvent
from gcs.link.framing import (
    GCS_COMPID,
    GCS_SYSID,
    MAGIC_V1,
    MAGIC_V2,
    FrameSplitter,
    Framing,
    Peer,
    crc16,
    crc_ok,
    frame_header,
    peer_key,
)
from gcs.link.signing import IFLAG_SIGNED as _IFLAG_SIGNED
from gcs.link.signing import SIGNATURE_LEN as _SIGNATURE_LEN
from gcs.link.signing import SignatureVerifier, is_signed, key_id

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True, slots=True)
class Decoded:
    """What one datagram (or stream chunk) decoded to.

    ``nbytes_in == nbytes_accepted + sum(r.nbytes for r in rejections) + nbytes_pending``.
    ``verified_frames`` (signing on only) holds, untouched and in order, every
    frame whose signature checked out with our key -- including those then
    rejected for another reason (a ground station's frames claim our sysid 255):
    what a router may forward.
    """

    peer: str
    events: tuple[TelemetryEvent, ...]
    rejections: tuple[Rejection, ...]
    nbytes_in: int
    nbytes_accepted: int
    nbytes_pending: int = 0
    verified_frames: tuple[bytes, ...] = ()


@dataclass(frozen=True, kw_only=True, slots=True)
class PeerStats:
    """Counters of one source address: what arrived, what was decoded, what was dropped."""

    peer: str
    datagrams: int
    bytes_in: int
    frames_ok: int
    rejected: Mapping[str, int]
    sysids: frozenset[int]

    @property
    def rejected_total(self) -> int:
        """All rejections, whatever the reason."""
        return sum(self.rejected.values())


SIGNING_REJECT_REASONS: tuple[str, ...] = ("unsigned", "bad_signature", "replay", "stale_timestamp")
"""The rejection reasons of a codec with a signing key, in :class:`SigningStatus` order."""


@dataclass(frozen=True, kw_only=True, slots=True)
class SigningStatus:
    """What the codec knows about one system id's signing.

    Attributes
    ----------
    enabled : bool
        The codec has a key (it then accepts only frames signed with it).
    key_id : str or None
        :func:`gcs.link.signing.key_id` of that key (never the key itself).
    frames_verified : int
        Frames from this sysid whose signature checked out (signing on only).
    last_accepted_signed : bool or None
        Whether the newest accepted frame of this sysid carried a signature
        (verified when ``enabled``; without a key the flag is unverified); None
        before any accepted frame.
    rejected : Mapping[str, int]
        Frames claiming this sysid dropped for each of :data:`SIGNING_REJECT_REASONS`
        (zeros included).
    """

    enabled: bool
    key_id: str | None
    frames_verified: int
    last_accepted_signed: bool | None
    rejected: Mapping[str, int]

    @property
    def vehicle_signed(self) -> bool:
        """Signing on and the newest accepted frame was signed and verified."""
        return self.enabled and bool(self.last_accepted_signed)


class _PeerState:
    __slots__ = ("bytes_in", "datagrams", "frames_ok", "mav", "rejected", "splitter", "sysids")

    def __init__(self, own_sysid: int, own_compid: int) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=own_sysid, srcComponent=own_compid)
        self.mav.robust_parsing = True
        self.splitter = FrameSplitter()
        self.datagrams = 0
        self.bytes_in = 0
        self.frames_ok = 0
        self.rejected: Counter[str] = Counter()
        self.sysids: set[int] = set()


_REASONS_FROM_PYMAVLINK: tuple[tuple[str, str], ...] = (
    ("crc", "bad_crc"),
    ("signature", "bad_signature"),
    ("incompat_flags", "bad_incompat_flags"),
    ("prefix", "bad_prefix"),
)


def _reason_of(pymavlink_reason: str) -> str:
    low = pymavlink_reason.lower()
    for key, reason in _REASONS_FROM_PYMAVLINK:
        if key in low:
            return reason
    return "decode_error"


class MavlinkCodec(CommandEncoder):
    """Bytes <-> events for one GCS identity, with per-peer parsers and counters.

    Parameters
    ----------
    own_sysid, own_compid : int
        Our identity in outgoing frames (255/190 like MAVProxy and QGC);
        incoming frames claiming ``own_sysid`` are rejected as spoofed.
    fast_path : bool
        Decode the hot telemetry types with ``struct`` (see the module
        docstring); False sends every frame through pymavlink.
    max_peers : int
        Peers (source addresses) kept; the oldest is forgotten beyond this, so
        a flood of spoofed addresses cannot grow memory without bound.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key (:mod:`gcs.link.signing`): accept only
        frames signed with it, sign everything packed (see the module docstring).
    signing_link_id : int
        Link id in our signatures (0..255); with the sysid/compid it names our
        stream for the receiver's replay check.
    signing_clock : callable
        Unix-time clock, s, read by :meth:`pack` when it is given no ``now_unix_s``
        (only with a key), to keep the signing timestamp on the wall clock; the
        transport layer passes its own clock (tests a fake one).
    """

    def __init__(
        self,
        *,
        own_sysid: int = GCS_SYSID,
        own_compid: int = GCS_COMPID,
        fast_path: bool = True,
        max_peers: int = 1024,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
        signing_clock: Callable[[], float] = time.time,
    ) -> None:
        if max_peers < 1:
            raise ValueError("max_peers must be >= 1")
        super().__init__(
            own_sysid=own_sysid,
            own_compid=own_compid,
            signing_key=signing_key,
            signing_link_id=signing_link_id,
            signing_clock=signing_clock,
        )
        self.fast_path = fast_path
        self._max_peers = max_peers
        self._peers: dict[str, _PeerState] = {}
        self._keys: dict[Any, str] = {}  # (host, port) -> "host:port", cached
        self._rejected_by_sysid: dict[int, Counter[str]] = {}
        self._verifier: SignatureVerifier | None = None
        self._key_id: str | None = None
        self._verified_by_sysid: Counter[int] = Counter()
        self._last_signed: dict[int, bool] = {}
        if signing_key is not None:
            self._verifier = SignatureVerifier(signing_key)
            self._key_id = key_id(signing_key)

    @property
    def signing(self) -> bool:
        """Whether the codec has a signing key."""
        return self._verifier is not None

    @property
    def signing_key_id(self) -> str | None:
        """:func:`gcs.link.signing.key_id` of the key (None without one)."""
        return self._key_id

    # ----------------------------------------------------------------- decoding
    def decode_datagram(
        self,
        data: bytes | bytearray,
        *,
        rx_time_s: float,
        peer: Peer,
        framing: Framing | None = None,
    ) -> Decoded:
        """Decode one UDP datagram received at ``rx_time_s`` (Unix s) from ``peer``.

        Never raises on any content of ``data``; a frame cut off by the end of
        the datagram is rejected as ``truncated``. ``framing``: its frames as the
        transport cut them (:class:`gcs.link.transport.Datagram`); cut here if not given.
        """
        key = self._keys.get(peer)
        if key is None:
            key = peer_key(peer)
            if len(self._keys) < 4 * self._max_peers:
                self._keys[peer] = key
        state = self._peer(key)
        state.datagrams += 1
        state.bytes_in += len(data)
        events: list[TelemetryEvent] = []
        rejections: list[Rejection] = []
        if not data:
            self._reject(state, rejections, key, "empty", 0)
            return Decoded(
                peer=key, events=(), rejections=tuple(rejections), nbytes_in=0, nbytes_accepted=0
            )
        buf = data if isinstance(data, bytes) else bytes(data)
        cut = framing or Framing.of(buf)
        spans, rest = cut.spans, cut.rest
        accepted = 0
        verified: list[bytes] = []
        for a, b, is_frame in spans:
            if is_frame:
                accepted += self._decode_frame(
                    state, key, buf[a:b], rx_time_s, events, rejections, verified
                )
            else:
                self._reject(state, rejections, key, "bad_prefix", b - a)
        if rest < len(buf):
            self._reject(state, rejections, key, "truncated", len(buf) - rest)
        return Decoded(
            peer=key,
            events=tuple(events),
            rejections=tuple(rejections),
            nbytes_in=len(buf),
            nbytes_accepted=accepted,
            verified_frames=tuple(verified),
        )

    def decode_stream(self, data: bytes | bytearray, *, rx_time_s: float, peer: Peer) -> Decoded:
        """Decode a chunk of a byte stream (TCP); a partial frame waits for the next chunk."""
        key = peer_key(peer)
        state = self._peer(key)
        state.bytes_in += len(data)
        events: list[TelemetryEvent] = []
        rejections: list[Rejection] = []
        accepted = 0
        verified: list[bytes] = []
        for chunk, is_frame in state.splitter.feed(data):
            if is_frame:
                accepted += self._decode_frame(
                    state, key, chunk, rx_time_s, events, rejections, verified
                )
            else:
                self._reject(state, rejections, key, "bad_prefix", len(chunk))
        return Decoded(
            peer=key,
            events=tuple(events),
            rejections=tuple(rejections),
            nbytes_in=len(data),
            nbytes_accepted=accepted,
            nbytes_pending=state.splitter.pending,
            verified_frames=tuple(verified),
        )

    def _decode_frame(
        self,
        state: _PeerState,
        key: str,
        frame: bytes,
        rx_time_s: float,
        events: list[TelemetryEvent],
        rejections: list[Rejection],
        verified: list[bytes],
    ) -> int:
        """Decode one complete frame; append an event or a rejection; return bytes accepted."""
        n = len(frame)
        sysid, compid, seq, msgid = frame_header(frame)
        values: Sequence[Any]
        builder: Builder
        crc_checked = False
        if self._verifier is not None:
            cls = mavlink2.mavlink_map.get(msgid)
            if cls is not None:
                if not crc_ok(frame, cls.crc_extra):
                    self._reject(state, rejections, key, "bad_crc", n, None, msgid)
                    return 0
                crc_checked = True
            verdict = self._verifier.check(frame, rx_time_s)
            if verdict != "ok":
                # "malformed" (a signed frame too short for its signature) cannot
                # come out of split_frames; count it as a bad signature if it does
                reason: str = "bad_signature" if verdict == "malformed" else verdict
                owner = sysid if crc_checked else None
                self._reject(state, rejections, key, reason, n, owner, msgid)
                return 0
            verified.append(frame)
        fast = FAST_TYPES.get(msgid) if self.fast_path else None
        # unsigned frames; signed ones only once verified (pymavlink does not check them)
        flags = 0 if frame[0] == MAGIC_V1 else frame[2]
        if fast is not None and (flags == 0 or (crc_checked and flags == _IFLAG_SIGNED)) and n >= 8:
            hlen = 10 if frame[0] == MAGIC_V2 else 6
            end = n - 2 - (_SIGNATURE_LEN if flags else 0)
            crc_rx = frame[end] | (frame[end + 1] << 8)
            if not crc_checked and crc16(memoryview(frame)[1:end], fast.crc_extra) != crc_rx:
                self._reject(state, rejections, key, "bad_crc", n, None, msgid)
                return 0
            payload = frame[hlen:end]
            size = fast.unpacker.size
            if len(payload) < size:  # MAVLink 2 trims trailing zero bytes of the payload
                payload = payload + bytes(size - len(payload))
            raw = fast.unpacker.unpack(payload[:size])
            values = [raw[i] for i in fast.wire_index]
            builder = fast.builder
        else:
            msg = self._pymavlink_decode(state, frame)
            if msg is None:
                self._reject(
                    state,
                    rejections,
                    key,
                    "decode_error",
                    n,
                    None,
                    None,
                    "pymavlink returned nothing for a complete frame",
                )
                return 0
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                reason = _reason_of(str(msg.reason))
                self._reject(state, rejections, key, reason, n, None, None, str(msg.reason))
                return 0
            if mtype.startswith("UNKNOWN_"):
                self._reject(state, rejections, key, "unknown_msgid", n, None, msgid)
                return 0
            known = BUILDERS.get(msgid)
            if known is not None:
                builder = known
                values = [getattr(msg, f) for f in msg.fieldnames]
            else:
                fields = msg.to_dict()
                fields.pop("mavpackettype", None)
                values = (msgid, mtype, MappingProxyType(fields))
                builder = build_other
        if sysid == 0:
            self._reject(state, rejections, key, "sysid_zero", n, sysid, msgid)
            return 0
        if sysid == self.own_sysid:
            self._reject(state, rejections, key, "spoofed_own_sysid", n, sysid, msgid)
            return 0
        try:
            event = builder(values, (sysid, compid, seq, rx_time_s))
        except (ValueError, TypeError, IndexError) as exc:
            self._reject(state, rejections, key, "invalid_value", n, sysid, msgid, str(exc))
            return 0
        events.append(event)
        state.frames_ok += 1
        state.sysids.add(sysid)
        self._last_signed[sysid] = is_signed(frame)
        if self._verifier is not None:
            self._verified_by_sysid[sysid] += 1
        return n

    @staticmethod
    def _pymavlink_decode(state: _PeerState, frame: bytes) -> Any:
        mav = state.mav
        try:
            msgs = mav.parse_buffer(frame)
        except Exception as exc:  # robust_parsing should prevent this; never let it escape
            logger.debug("pymavlink raised on a frame: %s", exc)
            msgs = None
        # our framing matches pymavlink's, so the buffer is empty now; make sure
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        if not msgs:
            return None
        return msgs[0]

    def _peer(self, key: str) -> _PeerState:
        state = self._peers.get(key)
        if state is None:
            if len(self._peers) >= self._max_peers:
                self._peers.pop(next(iter(self._peers)))
            state = _PeerState(self.own_sysid, self.own_compid)
            self._peers[key] = state
        return state

    def _reject(
        self,
        state: _PeerState,
        out: list[Rejection],
        key: str,
        reason: str,
        nbytes: int,
        sysid: int | None = None,
        msgid: int | None = None,
        detail: str = "",
    ) -> None:
        state.rejected[reason] += 1
        if sysid is not None:
            self._rejected_by_sysid.setdefault(sysid, Counter())[reason] += 1
        out.append(
            Rejection(
                peer=key, reason=reason, nbytes=nbytes, sysid=sysid, msgid=msgid, detail=detail
            )
        )

    # ----------------------------------------------------------------- counters
    def peers(self) -> list[str]:
        """Source addresses seen (``host:port``), oldest first."""
        return list(self._peers)

    def peer_stats(self, peer: Peer) -> PeerStats:
        """A snapshot of one peer's counters (zeros for an unknown peer)."""
        key = peer_key(peer)
        s = self._peers.get(key)
        if s is None:
            return PeerStats(
                peer=key,
                datagrams=0,
                bytes_in=0,
                frames_ok=0,
                rejected=MappingProxyType({}),
                sysids=frozenset(),
            )
        return PeerStats(
            peer=key,
            datagrams=s.datagrams,
            bytes_in=s.bytes_in,
            frames_ok=s.frames_ok,
            rejected=MappingProxyType(dict(s.rejected)),
            sysids=frozenset(s.sysids),
        )

    def rejected_by_sysid(self, sysid: int) -> Mapping[str, int]:
        """Rejections whose frame had a readable, CRC-checked header claiming ``sysid``."""
        return MappingProxyType(dict(self._rejected_by_sysid.get(sysid, {})))

    def signing_status(self, sysid: int) -> SigningStatus:
        """Signing of ``sysid`` as seen here: verified frames, rejections by reason, last frame."""
        by_reason = self._rejected_by_sysid.get(sysid, Counter())
        return SigningStatus(
            enabled=self._verifier is not None,
            key_id=self._key_id,
            frames_verified=self._verified_by_sysid.get(sysid, 0),
            last_accepted_signed=self._last_signed.get(sysid),
            rejected=MappingProxyType({r: by_reason.get(r, 0) for r in SIGNING_REJECT_REASONS}),
        )
