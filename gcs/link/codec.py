"""Sans-I/O MAVLink codec: datagram bytes -> typed events, commands -> bytes.

No sockets, clocks or files here: the caller passes the bytes, its receive
time and the source address, and gets back frozen events and counted
rejections (see :mod:`gcs.link.events`). The invariant, checked by a fuzz test,
is the h11 one adapted to a lossy link: every input byte either belongs to a
frame that became an event, or is accounted for by a :class:`Rejection` with a
reason -- nothing raises and nothing absurd gets through.

How a datagram is decoded
-------------------------
1. :func:`split_frames` cuts the bytes at MAVLink frame boundaries, exactly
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
import math
import struct
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.events import (
    AdsbVehicle,
    Attitude,
    BatteryStatus,
    CommandAck,
    ExtendedSysState,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    OtherMessage,
    ParamValue,
    PositionTargetLocalNed,
    Rejection,
    StatusText,
    SysStatus,
    SystemTime,
    TelemetryEvent,
    Timesync,
    Vec3,
)
from gcs.link.signing import IFLAG_SIGNED as _IFLAG_SIGNED
from gcs.link.signing import (
    KEY_LEN,
    SignatureVerifier,
    advance_outgoing,
    configure_outgoing,
    is_signed,
    key_id,
    signing_timestamp,
)
from gcs.link.signing import SIGNATURE_LEN as _SIGNATURE_LEN

logger = logging.getLogger(__name__)

#: The GCS identity: ArduPilot's GCS failsafe only counts heartbeats from SYSID_MYGCS = 255.
GCS_SYSID = 255
#: MAV_COMP_ID_MISSIONPLANNER, what MAVProxy and QGroundControl use.
GCS_COMPID = 190

_MAGIC_V1 = 0xFE
_MAGIC_V2 = 0xFD

Peer = str | tuple[str, int] | tuple[Any, ...]
Header = tuple[int, int, int, float]  # sysid, compid, seq, rx_time_s


def peer_key(peer: Peer) -> str:
    """Normalise a source address (``(host, port)`` or a string) to ``"host:port"``."""
    if isinstance(peer, str):
        return peer
    return f"{peer[0]}:{peer[1]}"


# --------------------------------------------------------------------------- framing
def frame_length(buf: bytes | bytearray | memoryview, start: int) -> int | None:
    """Length in bytes of the frame whose magic byte is at ``buf[start]``.

    None when the header is not yet complete enough to tell (pymavlink's
    framing rule: ``len + 8`` for v1, ``len + 12 (+13 signed)`` for v2).
    """
    n = len(buf)
    if buf[start] == _MAGIC_V2:
        if start + 3 > n:
            return None
        extra = _SIGNATURE_LEN if buf[start + 2] & _IFLAG_SIGNED else 0
        return int(buf[start + 1]) + 12 + extra
    if start + 2 > n:
        return None
    return int(buf[start + 1]) + 8


def split_frames(buf: bytes | bytearray) -> tuple[list[tuple[int, int, bool]], int]:
    """Cut ``buf`` into MAVLink frames and garbage runs.

    Returns
    -------
    spans : list of (start, end, is_frame)
        Consecutive byte ranges covering ``buf[:rest]``; ``is_frame`` is False
        for bytes that precede a magic byte (0xFE or 0xFD).
    rest : int
        Start of an incomplete frame at the end (``len(buf)`` if none).
    """
    spans: list[tuple[int, int, bool]] = []
    n = len(buf)
    i = 0
    while i < n:
        b = buf[i]
        if b != _MAGIC_V2 and b != _MAGIC_V1:
            j2 = buf.find(b"\xfd", i)
            j1 = buf.find(b"\xfe", i)
            j = min(j for j in (j1, j2, n) if j >= 0)
            spans.append((i, j, False))
            i = j
            continue
        length = frame_length(buf, i)
        if length is None or i + length > n:
            return spans, i
        spans.append((i, i + length, True))
        i += length
    return spans, n


class FrameSplitter:
    """Stateful :func:`split_frames` for a byte stream (TCP): keeps a partial frame.

    ``feed(data)`` returns the complete chunks, each ``(bytes, is_frame)``; a
    frame cut by a read boundary is completed by the next ``feed``.
    """

    def __init__(self, *, max_pending: int = 1 << 16) -> None:
        self._buf = bytearray()
        self._max_pending = max_pending

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray) -> list[tuple[bytes, bool]]:
        """Append ``data``; return the complete frames and garbage runs in order."""
        self._buf.extend(data)
        spans, rest = split_frames(self._buf)
        out = [(bytes(self._buf[a:b]), is_frame) for a, b, is_frame in spans]
        del self._buf[:rest]
        if len(self._buf) > self._max_pending:  # cannot happen for valid framing; be safe
            out.append((bytes(self._buf), False))
            self._buf.clear()
        return out


# --------------------------------------------------------------------------- results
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


# --------------------------------------------------------------------------- builders
# Each builder takes the field values in pymavlink's declaration order (cls.fieldnames)
# and the header, and returns an event; units are converted here (names say the unit).
Builder = Callable[[Sequence[Any], Header], TelemetryEvent]
_U16_MAX = 0xFFFF
_I16_MAX = 0x7FFF


def _b_heartbeat(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return Heartbeat(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        mav_type=v[0],
        autopilot=v[1],
        base_mode=v[2],
        custom_mode=v[3],
        system_status=v[4],
        mavlink_version=v[5],
    )


def _b_local_position_ned(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return LocalPositionNed(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        pos_ned_m=(v[1], v[2], v[3]),
        vel_ned_m_s=(v[4], v[5], v[6]),
    )


def _b_attitude(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return Attitude(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        rpy_rad=(v[1], v[2], v[3]),
        rates_frd_rad_s=(v[4], v[5], v[6]),
    )


def _b_global_position_int(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # MAVLink GLOBAL_POSITION_INT: lat/lon degE7, alt mm, v cm/s, hdg cdeg (UINT16_MAX unknown)
    return GlobalPositionInt(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        lat_deg=v[1] * 1e-7,
        lon_deg=v[2] * 1e-7,
        alt_amsl_m=v[3] * 1e-3,
        relative_alt_m=v[4] * 1e-3,
        vel_ned_m_s=(v[5] * 1e-2, v[6] * 1e-2, v[7] * 1e-2),
        hdg_deg=None if v[8] == _U16_MAX else v[8] * 1e-2,
    )


def _b_home_position(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return HomePosition(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        lat_deg=v[0] * 1e-7,
        lon_deg=v[1] * 1e-7,
        alt_amsl_m=v[2] * 1e-3,
        pos_ned_m=(v[3], v[4], v[5]),
        q=tuple(v[6]),
        time_usec=v[10],
    )


def _b_sys_status(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return SysStatus(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        sensors_present=v[0],
        sensors_enabled=v[1],
        sensors_health=v[2],
        load_pct=v[3] * 0.1,
        voltage_battery_v=None if v[4] == _U16_MAX else v[4] * 1e-3,
        current_battery_a=None if v[5] == -1 else v[5] * 1e-2,
        battery_remaining_pct=None if v[6] == -1 else v[6],
        drop_rate_comm_pct=v[7] * 1e-2,
        errors_comm=v[8],
    )


def _b_extended_sys_state(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return ExtendedSysState(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], vtol_state=v[0], landed_state=v[1]
    )


def _masked_group(values: Sequence[float], mask: int, bits: int) -> Vec3 | None:
    if mask & bits == bits:
        return None
    b0 = bits & -bits  # lowest bit of the group
    return (
        0.0 if mask & b0 else float(values[0]),
        0.0 if mask & (b0 << 1) else float(values[1]),
        0.0 if mask & (b0 << 2) else float(values[2]),
    )


def _b_position_target_local_ned(v: Sequence[Any], h: Header) -> TelemetryEvent:
    mask = v[2]
    return PositionTargetLocalNed(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        coordinate_frame=v[1],
        type_mask=mask,
        pos_ned_m=_masked_group(v[3:6], mask, 0x007),
        vel_ned_m_s=_masked_group(v[6:9], mask, 0x038),
        acc_ned_m_s2=_masked_group(v[9:12], mask, 0x1C0),
        yaw_rad=None if mask & 0x400 else v[12],
        yaw_rate_rad_s=None if mask & 0x800 else v[13],
    )


def _b_system_time(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return SystemTime(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], time_unix_usec=v[0], time_boot_ms=v[1]
    )


def _b_timesync(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return Timesync(sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], tc1=v[0], ts1=v[1])


def _b_command_ack(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return CommandAck(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        command=v[0],
        result=v[1],
        progress=v[2],
        result_param2=v[3],
        target_system=v[4],
        target_component=v[5],
    )


def _text(x: Any) -> str:
    if isinstance(x, bytes | bytearray):
        return bytes(x).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(x)


def _b_param_value(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return ParamValue(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        param_id=_text(v[0]),
        param_value=float(v[1]),
        param_type=v[2],
        param_count=v[3],
        param_index=v[4],
    )


def _b_adsb_vehicle(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # ADSB_VEHICLE: degE7, altitude mm, heading cdeg, velocities cm/s
    return AdsbVehicle(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        icao_address=v[0],
        lat_deg=v[1] * 1e-7,
        lon_deg=v[2] * 1e-7,
        altitude_type=v[3],
        altitude_m=v[4] * 1e-3,
        heading_deg=v[5] * 1e-2,
        hor_velocity_m_s=v[6] * 1e-2,
        ver_velocity_m_s=v[7] * 1e-2,
        callsign=_text(v[8]),
        emitter_type=v[9],
        tslc_s=v[10],
        flags=v[11],
        squawk=v[12],
    )


def _b_battery_status(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # BATTERY_STATUS: temperature cdegC (INT16_MAX unknown), voltages mV (UINT16_MAX unused),
    # current cA (-1 unknown), consumed mAh / hJ (-1 unknown)
    return BatteryStatus(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        battery_id=v[0],
        battery_function=v[1],
        battery_type=v[2],
        temperature_c=None if v[3] == _I16_MAX else v[3] * 1e-2,
        cell_voltages_v=tuple(c * 1e-3 for c in v[4] if c != _U16_MAX),
        current_battery_a=None if v[5] == -1 else v[5] * 1e-2,
        current_consumed_mah=None if v[6] == -1 else v[6],
        energy_consumed_hj=None if v[7] == -1 else v[7],
        battery_remaining_pct=None if v[8] == -1 else v[8],
    )


def _b_statustext(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return StatusText(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], severity=v[0], text=_text(v[1])
    )


_BUILDERS: dict[int, Builder] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: _b_heartbeat,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _b_local_position_ned,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: _b_attitude,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _b_global_position_int,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: _b_home_position,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: _b_sys_status,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _b_extended_sys_state,
    mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _b_position_target_local_ned,
    mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: _b_system_time,
    mavlink2.MAVLINK_MSG_ID_TIMESYNC: _b_timesync,
    mavlink2.MAVLINK_MSG_ID_COMMAND_ACK: _b_command_ack,
    mavlink2.MAVLINK_MSG_ID_PARAM_VALUE: _b_param_value,
    mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE: _b_adsb_vehicle,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: _b_battery_status,
    mavlink2.MAVLINK_MSG_ID_STATUSTEXT: _b_statustext,
}


@dataclass(frozen=True, slots=True)
class _FastType:
    crc_extra: int
    unpacker: struct.Struct
    wire_index: tuple[int, ...]  # declaration-order field i is unpacked value wire_index[i]
    builder: Builder


def _fast_type(msgid: int) -> _FastType:
    cls = mavlink2.mavlink_map[msgid]
    if sum(cls.lengths) != len(cls.lengths):
        raise ValueError(f"{cls.msgname} has array fields; not for the fast path")
    return _FastType(
        crc_extra=cls.crc_extra,
        unpacker=cls.unpacker,
        wire_index=tuple(cls.orders),
        builder=_BUILDERS[msgid],
    )


_FAST: dict[int, _FastType] = {
    mid: _fast_type(mid)
    for mid in (
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink2.MAVLINK_MSG_ID_ATTITUDE,
        mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink2.MAVLINK_MSG_ID_TIMESYNC,
    )
}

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


_mcrf4xx: Callable[..., int] | None = getattr(mavlink2, "mcrf4xx", None)


def _crc16(data: bytes | bytearray | memoryview, crc_extra: int) -> int:
    # CRC-16/MCRF4XX over header[1:] + payload, then the message's CRC_EXTRA byte
    # (MAVLink serialization spec); pymavlink's fastcrc binding when it has one.
    if _mcrf4xx is not None:
        return _mcrf4xx(_EXTRA_BYTES[crc_extra], _mcrf4xx(data))
    crc = mavlink2.x25crc(bytes(data))
    crc.accumulate(_EXTRA_BYTES[crc_extra])
    return int(crc.crc)


_EXTRA_BYTES: tuple[bytes, ...] = tuple(bytes((i,)) for i in range(256))


def _frame_header(frame: bytes | bytearray) -> tuple[int, int, int, int]:
    """(sysid, compid, seq, msgid) of a complete frame (header fields unverified)."""
    if frame[0] == _MAGIC_V2:
        return frame[5], frame[6], frame[4], frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[3], frame[4], frame[2], frame[5]


def _crc_ok(frame: bytes | bytearray, crc_extra: int) -> bool:
    """Whether a complete frame's CRC (with the message's CRC_EXTRA) checks out."""
    sig = _SIGNATURE_LEN if frame[0] == _MAGIC_V2 and frame[2] & _IFLAG_SIGNED else 0
    end = len(frame) - 2 - sig
    return end >= 1 and _crc16(memoryview(frame)[1:end], crc_extra) == (
        frame[end] | (frame[end + 1] << 8)
    )


def verified_sysids(
    data: bytes | bytearray,
    *,
    own_sysid: int = GCS_SYSID,
    verifier: SignatureVerifier | None = None,
    now_unix_s: float = 0.0,
) -> set[int]:
    """System ids of the frames in ``data`` whose CRC checks out (known messages only).

    For routing replies (a transport learns sysid -> address from these), so
    that a corrupted or garbage datagram cannot redirect a vehicle's traffic.
    0 and ``own_sysid`` are never returned. With a ``verifier`` (signing on) a
    frame counts only if its signature checks out too (``now_unix_s``: receive
    time, for the replay rules), so an unsigned, foreign-key or replayed frame
    cannot steal a vehicle's route; the verifier must be this caller's own
    (it keeps replay state per stream). Without one, signatures are not checked.
    """
    out: set[int] = set()
    spans, _ = split_frames(data)
    for a, b, is_frame in spans:
        if not is_frame:
            continue
        frame = data[a:b]
        sysid, _, _, msgid = _frame_header(frame)
        cls = mavlink2.mavlink_map.get(msgid)
        if cls is None or sysid == 0 or sysid == own_sysid:
            continue
        if not _crc_ok(frame, cls.crc_extra):
            continue
        if verifier is None or verifier.check(frame, now_unix_s) == "ok":
            out.add(sysid)
    return out


# --------------------------------------------------------------------------- codec
class MavlinkCodec:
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
        if not 1 <= own_sysid <= 255 or not 0 <= own_compid <= 255:
            raise ValueError(f"bad own identity {own_sysid}/{own_compid}")
        if max_peers < 1:
            raise ValueError("max_peers must be >= 1")
        self.own_sysid = own_sysid
        self.own_compid = own_compid
        self.fast_path = fast_path
        self._max_peers = max_peers
        self._peers: dict[str, _PeerState] = {}
        self._keys: dict[Any, str] = {}  # (host, port) -> "host:port", cached
        self._rejected_by_sysid: dict[int, Counter[str]] = {}
        self._tx = mavlink2.MAVLink(None, srcSystem=own_sysid, srcComponent=own_compid)
        self._signing_clock = signing_clock
        self._verifier: SignatureVerifier | None = None
        self._key_id: str | None = None
        self._verified_by_sysid: Counter[int] = Counter()
        self._last_signed: dict[int, bool] = {}
        if signing_key is not None:
            configure_outgoing(
                self._tx, signing_key, link_id=signing_link_id, now_unix_s=signing_clock()
            )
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
    def decode_datagram(self, data: bytes | bytearray, *, rx_time_s: float, peer: Peer) -> Decoded:
        """Decode one UDP datagram received at ``rx_time_s`` (Unix s) from ``peer``.

        Never raises on any content of ``data``; a frame cut off by the end of
        the datagram is rejected as ``truncated``.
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
        spans, rest = split_frames(buf)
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
        sysid, compid, seq, msgid = _frame_header(frame)
        values: Sequence[Any]
        builder: Builder
        crc_checked = False
        if self._verifier is not None:
            cls = mavlink2.mavlink_map.get(msgid)
            if cls is not None:
                if not _crc_ok(frame, cls.crc_extra):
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
        fast = _FAST.get(msgid) if self.fast_path else None
        # unsigned frames; signed ones only once verified (pymavlink does not check them)
        flags = 0 if frame[0] == _MAGIC_V1 else frame[2]
        if fast is not None and (flags == 0 or (crc_checked and flags == _IFLAG_SIGNED)) and n >= 8:
            hlen = 10 if frame[0] == _MAGIC_V2 else 6
            end = n - 2 - (_SIGNATURE_LEN if flags else 0)
            crc_rx = frame[end] | (frame[end + 1] << 8)
            if not crc_checked and _crc16(memoryview(frame)[1:end], fast.crc_extra) != crc_rx:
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
            known = _BUILDERS.get(msgid)
            if known is not None:
                builder = known
                values = [getattr(msg, f) for f in msg.fieldnames]
            else:
                fields = msg.to_dict()
                fields.pop("mavpackettype", None)
                values = (msgid, mtype, MappingProxyType(fields))
                builder = _b_other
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

    # ----------------------------------------------------------------- encoding
    def pack(
        self, msg: Any, *, force_mavlink1: bool = False, now_unix_s: float | None = None
    ) -> bytes:
        """Serialise a pymavlink message with our identity and the next sequence number.

        With a signing key the frame is signed, its timestamp first moved up to
        ``now_unix_s`` (Unix s; default: the codec's ``signing_clock``).
        """
        if self._verifier is not None:
            if force_mavlink1:
                raise ValueError("a signing codec cannot send MAVLink 1 (it has no signature)")
            advance_outgoing(self._tx, self._signing_clock() if now_unix_s is None else now_unix_s)
        buf = bytes(msg.pack(self._tx, force_mavlink1=force_mavlink1))
        self._tx.seq = (self._tx.seq + 1) % 256
        return buf

    def setup_signing(
        self,
        target_sysid: int,
        key: bytes,
        *,
        now_unix_s: float,
        target_compid: int = 1,
    ) -> bytes:
        """SETUP_SIGNING (256) giving ``target_sysid`` the 32-byte ``key``, as MAVProxy does.

        MAVProxy's ``signing setup`` (``mavproxy_signing.py``) sends the key and
        ``initial_timestamp`` = its own signing timestamp now (10 µs units since
        2015-01-01), then signs with the key itself. The frame is signed only if
        this codec already is (a vehicle without a key accepts it either way).
        The key crosses the link in clear: set it up on a link you trust.
        """
        if not isinstance(key, bytes | bytearray) or len(key) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes")
        return self.pack(
            self._tx.setup_signing_encode(
                target_sysid, target_compid, bytes(key), signing_timestamp(now_unix_s)
            ),
            now_unix_s=now_unix_s,
        )

    def heartbeat(self) -> bytes:
        """The GCS HEARTBEAT: type MAV_TYPE_GCS, autopilot MAV_AUTOPILOT_INVALID, state ACTIVE.

        Send at 1 Hz: ArduPilot's and PX4's GCS-loss failsafes watch it.
        """
        return self.pack(
            self._tx.heartbeat_encode(
                mavlink2.MAV_TYPE_GCS,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )

    def command_long(
        self,
        target_sysid: int,
        command: int,
        params: Sequence[float] = (),
        *,
        target_compid: int = 1,
        confirmation: int = 0,
    ) -> bytes:
        """COMMAND_LONG with up to 7 params (missing ones are 0; NaN means "default" to PX4)."""
        p = [float(x) for x in params]
        if len(p) > 7:
            raise ValueError(f"COMMAND_LONG has 7 params, got {len(p)}")
        p += [0.0] * (7 - len(p))
        return self.pack(
            self._tx.command_long_encode(target_sysid, target_compid, command, confirmation, *p)
        )

    def command_int(
        self,
        target_sysid: int,
        command: int,
        *,
        frame: int = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        params: Sequence[float] = (),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        target_compid: int = 1,
    ) -> bytes:
        """COMMAND_INT: params 1-4, ``x``/``y`` as integers (degE7 for global frames), ``z``."""
        p = [float(v) for v in params]
        if len(p) > 4:
            raise ValueError(f"COMMAND_INT has 4 float params, got {len(p)}")
        p += [0.0] * (4 - len(p))
        return self.pack(
            self._tx.command_int_encode(
                target_sysid, target_compid, frame, command, 0, 0, *p, int(x), int(y), float(z)
            )
        )

    def arm(self, target_sysid: int, armed: bool, *, force: bool = False) -> bytes:
        """MAV_CMD_COMPONENT_ARM_DISARM (param2 = 21196 forces it, as in ArduPilot/PX4)."""
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if armed else 0.0, 21196.0 if force else 0.0),
        )

    def takeoff(self, target_sysid: int, altitude_m: float) -> bytes:
        """MAV_CMD_NAV_TAKEOFF to ``altitude_m`` above home (param7)."""
        if not math.isfinite(altitude_m) or altitude_m <= 0:
            raise ValueError(f"takeoff altitude must be > 0 m, got {altitude_m}")
        nan = math.nan
        return self.command_long(
            target_sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, altitude_m)
        )

    def land(self, target_sysid: int) -> bytes:
        """MAV_CMD_NAV_LAND at the current position."""
        nan = math.nan
        return self.command_long(target_sysid, mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan))

    def set_mode(self, target_sysid: int, base_mode: int, custom_mode: int) -> bytes:
        """The SET_MODE message (see :func:`gcs.link.events.encode_mode` for the numbers)."""
        return self.pack(self._tx.set_mode_encode(target_sysid, base_mode, custom_mode))

    def do_set_mode(self, target_sysid: int, base_mode: int, custom_mode: int) -> bytes:
        """MAV_CMD_DO_SET_MODE as COMMAND_LONG (acknowledged, unlike SET_MODE).

        PX4 takes the main mode in param2 and the sub mode in param3, so its
        custom_mode ``(main << 16) | (sub << 24)`` is split here; ArduPilot
        takes its mode number in param2.
        """
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main or sub:  # PX4 encoding
            params: tuple[float, ...] = (float(base_mode), float(main), float(sub))
        else:
            params = (float(base_mode), float(custom_mode))
        return self.command_long(target_sysid, mavlink2.MAV_CMD_DO_SET_MODE, params)

    def set_position_target_local_ned(
        self,
        target_sysid: int,
        *,
        time_boot_ms: int,
        pos_ned_m: Sequence[float] | None = None,
        vel_ned_m_s: Sequence[float] | None = None,
        acc_ned_m_s2: Sequence[float] | None = None,
        yaw_rad: float | None = None,
        yaw_rate_rad_s: float | None = None,
        target_compid: int = 1,
    ) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, with the matching type_mask.

        The mask sets the *ignore* bit of every group not given (1|2|4
        position, 8|16|32 velocity, 64|128|256 acceleration, 1024 yaw, 2048
        yaw rate; force 512 never): position only gives 0x0DF8, velocity only
        0x0DC7, position + velocity 0x0DC0 -- ArduCopter's masks. See
        :func:`setpoint_type_mask`.
        """
        mask = setpoint_type_mask(
            pos=pos_ned_m is not None,
            vel=vel_ned_m_s is not None,
            acc=acc_ned_m_s2 is not None,
            yaw=yaw_rad is not None,
            yaw_rate=yaw_rate_rad_s is not None,
        )
        p = _vec3_or_zero("pos_ned_m", pos_ned_m)
        v = _vec3_or_zero("vel_ned_m_s", vel_ned_m_s)
        a = _vec3_or_zero("acc_ned_m_s2", acc_ned_m_s2)
        yaw = _finite_or_zero("yaw_rad", yaw_rad)
        yaw_rate = _finite_or_zero("yaw_rate_rad_s", yaw_rate_rad_s)
        if not 0 <= time_boot_ms <= 0xFFFFFFFF:
            raise ValueError(f"time_boot_ms must fit uint32, got {time_boot_ms}")
        return self.pack(
            self._tx.set_position_target_local_ned_encode(
                int(time_boot_ms),
                target_sysid,
                target_compid,
                mavlink2.MAV_FRAME_LOCAL_NED,
                mask,
                *p,
                *v,
                *a,
                yaw,
                yaw_rate,
            )
        )

    def timesync_request(self, now_s: float) -> tuple[bytes, int]:
        """TIMESYNC request: ``tc1 = 0``, ``ts1 = now`` in ns; returns (bytes, ts1_ns).

        The reply echoes ts1, so round trip = reply receive time - ts1 (give
        ``ts1_ns`` to :meth:`gcs.link.tracker.VehicleTracker.timesync_sent`).
        """
        ts1_ns = round(now_s * 1e9)
        return self.pack(self._tx.timesync_encode(0, ts1_ns)), ts1_ns

    def timesync_reply(self, request: Timesync, now_s: float) -> bytes:
        """Answer a peer's TIMESYNC request: ``tc1 = our time (ns)``, ``ts1`` echoed."""
        return self.pack(self._tx.timesync_encode(round(now_s * 1e9), request.ts1))

    def param_set(
        self,
        target_sysid: int,
        name: str,
        value: float,
        *,
        param_type: int = mavlink2.MAV_PARAM_TYPE_REAL32,
        target_compid: int = 1,
    ) -> bytes:
        """PARAM_SET of one parameter (name <= 16 ASCII characters)."""
        return self.pack(
            self._tx.param_set_encode(
                target_sysid, target_compid, _param_id(name), float(value), param_type
            )
        )

    def param_request_read(
        self, target_sysid: int, name: str = "", *, index: int = -1, target_compid: int = 1
    ) -> bytes:
        """PARAM_REQUEST_READ by name (index -1) or by index."""
        return self.pack(
            self._tx.param_request_read_encode(target_sysid, target_compid, _param_id(name), index)
        )

    def param_request_list(self, target_sysid: int, *, target_compid: int = 1) -> bytes:
        """PARAM_REQUEST_LIST: the vehicle answers with every PARAM_VALUE."""
        return self.pack(self._tx.param_request_list_encode(target_sysid, target_compid))

    def request_message(self, target_sysid: int, msgid: int, *, target_compid: int = 1) -> bytes:
        """MAV_CMD_REQUEST_MESSAGE (512): ask for one instance of message ``msgid``."""
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_REQUEST_MESSAGE,
            (float(msgid),),
            target_compid=target_compid,
        )

    def set_message_interval(
        self, target_sysid: int, msgid: int, rate_hz: float, *, target_compid: int = 1
    ) -> bytes:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511): stream ``msgid`` at ``rate_hz``.

        ``rate_hz > 0`` sends interval ``1e6 / rate_hz`` µs; 0 disables the
        stream (interval -1).
        """
        if not math.isfinite(rate_hz) or rate_hz < 0:
            raise ValueError(f"rate_hz must be >= 0, got {rate_hz}")
        interval_us = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
            (float(msgid), interval_us),
            target_compid=target_compid,
        )


def _b_other(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return OtherMessage(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], msgid=v[0], msg_type=v[1], fields=v[2]
    )


def setpoint_type_mask(
    *, pos: bool, vel: bool, acc: bool, yaw: bool = False, yaw_rate: bool = False
) -> int:
    """SET_POSITION_TARGET_* ``type_mask``: ignore bits of the groups *not* used."""
    if not (pos or vel or acc):
        raise ValueError("a setpoint needs at least one of position, velocity, acceleration")
    mask = 0
    if not pos:
        mask |= 0x007
    if not vel:
        mask |= 0x038
    if not acc:
        mask |= 0x1C0
    if not yaw:
        mask |= 0x400
    if not yaw_rate:
        mask |= 0x800
    return mask


def _vec3_or_zero(name: str, value: Sequence[float] | None) -> tuple[float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0)
    vals = tuple(float(x) for x in value)
    if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return (vals[0], vals[1], vals[2])


def _finite_or_zero(name: str, value: float | None) -> float:
    if value is None:
        return 0.0
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return float(value)


def _param_id(name: str) -> bytes:
    raw = name.encode("ascii")
    if len(raw) > 16:
        raise ValueError(f"parameter name {name!r} is longer than 16 characters")
    return raw
