"""MAVLink framing: frame boundaries, CRCs and the GCS identity, without decoding.

:func:`split_frames` cuts bytes at frame boundaries exactly as pymavlink's parser
does (v1 magic 0xFE: ``len + 8`` bytes; v2 magic 0xFD: ``len + 12`` bytes, ``+ 13``
if signed); :func:`verified_sysids` tells which system ids a datagram's
CRC-valid (and, with a key, signature-valid) frames claim, for routing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.signing import IFLAG_SIGNED as _IFLAG_SIGNED
from gcs.link.signing import SIGNATURE_LEN as _SIGNATURE_LEN
from gcs.link.signing import SignatureVerifier

#: The GCS identity: ArduPilot's GCS failsafe only counts heartbeats from SYSID_MYGCS = 255.
GCS_SYSID = 255
#: MAV_COMP_ID_MISSIONPLANNER, what MAVProxy and QGroundControl use.
GCS_COMPID = 190

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD

Peer = str | tuple[str, int] | tuple[Any, ...]


def peer_key(peer: Peer) -> str:
    """Normalise a source address (``(host, port)`` or a string) to ``"host:port"``."""
    if isinstance(peer, str):
        return peer
    return f"{peer[0]}:{peer[1]}"


def frame_length(buf: bytes | bytearray | memoryview, start: int) -> int | None:
    """Length in bytes of the frame whose magic byte is at ``buf[start]``.

    None when the header is not yet complete enough to tell (pymavlink's
    framing rule: ``len + 8`` for v1, ``len + 12 (+13 signed)`` for v2).
    """
    n = len(buf)
    if buf[start] == MAGIC_V2:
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
        if b != MAGIC_V2 and b != MAGIC_V1:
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


@dataclass(frozen=True, slots=True)
class Framing:
    """Where one datagram's frames are: :func:`split_frames` of it, cut once on receipt.

    The transport cuts every datagram it receives (:class:`gcs.link.transport.Datagram`
    carries the result); routing, the codec, the tlog and the service's forwarding read
    these spans instead of cutting the bytes again.
    """

    spans: tuple[tuple[int, int, bool], ...]
    """(start, end, is_frame) ranges covering ``data[:rest]``, as :func:`split_frames`."""
    rest: int
    """Start of an incomplete frame at the end (the length if none)."""

    @classmethod
    def of(cls, data: bytes | bytearray) -> Framing:
        """Cut ``data``."""
        spans, rest = split_frames(data)
        return cls(spans=tuple(spans), rest=rest)

    @classmethod
    def single(cls, n: int, *, is_frame: bool) -> Framing:
        """A chunk of ``n`` bytes a stream splitter already cut: one frame or one garbage run."""
        return cls(spans=((0, n, is_frame),) if n else (), rest=n)

    def frames(self, data: bytes | bytearray) -> Iterator[bytes | bytearray]:
        """The complete frames of ``data`` (the datagram these spans were cut from)."""
        return (data[a:b] for a, b, is_frame in self.spans if is_frame)

    @property
    def n_frames(self) -> int:
        """How many complete frames."""
        return sum(1 for _, _, is_frame in self.spans if is_frame)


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


_mcrf4xx: Callable[..., int] | None = getattr(mavlink2, "mcrf4xx", None)


def crc16(data: bytes | bytearray | memoryview, crc_extra: int) -> int:
    # CRC-16/MCRF4XX over header[1:] + payload, then the message's CRC_EXTRA byte
    # (MAVLink serialization spec); pymavlink's fastcrc binding when it has one.
    if _mcrf4xx is not None:
        return _mcrf4xx(_EXTRA_BYTES[crc_extra], _mcrf4xx(data))
    crc = mavlink2.x25crc(bytes(data))
    crc.accumulate(_EXTRA_BYTES[crc_extra])
    return int(crc.crc)


_EXTRA_BYTES: tuple[bytes, ...] = tuple(bytes((i,)) for i in range(256))


def frame_header(frame: bytes | bytearray) -> tuple[int, int, int, int]:
    """(sysid, compid, seq, msgid) of a complete frame (header fields unverified)."""
    if frame[0] == MAGIC_V2:
        return frame[5], frame[6], frame[4], frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[3], frame[4], frame[2], frame[5]


def crc_ok(frame: bytes | bytearray, crc_extra: int) -> bool:
    """Whether a complete frame's CRC (with the message's CRC_EXTRA) checks out."""
    sig = _SIGNATURE_LEN if frame[0] == MAGIC_V2 and frame[2] & _IFLAG_SIGNED else 0
    end = len(frame) - 2 - sig
    return end >= 1 and crc16(memoryview(frame)[1:end], crc_extra) == (
        frame[end] | (frame[end + 1] << 8)
    )


def verified_sysids(
    data: bytes | bytearray,
    *,
    own_sysid: int = GCS_SYSID,
    verifier: SignatureVerifier | None = None,
    now_unix_s: float = 0.0,
    framing: Framing | None = None,
) -> set[int]:
    """System ids of the frames in ``data`` whose CRC checks out (known messages only).

    For routing replies (a transport learns sysid -> address from these), so
    that a corrupted or garbage datagram cannot redirect a vehicle's traffic.
    0 and ``own_sysid`` are never returned. With a ``verifier`` (signing on) a
    frame counts only if its signature checks out too (``now_unix_s``: receive
    time, for the replay rules), so an unsigned, foreign-key or replayed frame
    cannot steal a vehicle's route; the verifier must be this caller's own
    (it keeps replay state per stream). Without one, signatures are not checked.
    ``framing``: the datagram's frames, if already cut.
    """
    out: set[int] = set()
    for frame in (framing or Framing.of(data)).frames(data):
        sysid, _, _, msgid = frame_header(frame)
        cls = mavlink2.mavlink_map.get(msgid)
        if cls is None or sysid == 0 or sysid == own_sysid:
            continue
        if not crc_ok(frame, cls.crc_extra):
            continue
        if verifier is None or verifier.check(frame, now_unix_s) == "ok":
            out.add(sysid)
    return out


def is_gcs_heartbeat(frame: bytes | bytearray) -> bool:
    """Whether a complete frame is a CRC-valid HEARTBEAT of type MAV_TYPE_GCS (a ground
    station announcing itself: QGroundControl, MAVProxy)."""
    _, _, _, msgid = frame_header(frame)
    if msgid != mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
        return False
    cls = mavlink2.mavlink_map[msgid]
    if not crc_ok(frame, cls.crc_extra):
        return False
    start = 10 if frame[0] == MAGIC_V2 else 6
    payload_len = frame[1]
    # HEARTBEAT payload: custom_mode (uint32), then type (uint8); MAVLink 2 drops trailing
    # zero bytes, so a short payload has type 0 (MAV_TYPE_GENERIC)
    return payload_len > 4 and frame[start + 4] == mavlink2.MAV_TYPE_GCS
