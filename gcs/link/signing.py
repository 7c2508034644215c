"""MAVLink 2 message signing, sans-I/O: keys, outgoing signing, incoming verification.

Facts used (MAVLink message-signing guide, https://mavlink.io/en/guide/message_signing.html):

* A signed MAVLink 2 frame has bit 0x01 (``MAVLINK_IFLAG_SIGNED``) in its
  incompatibility flags and 13 trailing bytes after the CRC: ``link_id`` (1 byte),
  ``timestamp`` (6 bytes, little-endian, units of 10 microseconds since
  2015-01-01T00:00:00Z) and ``signature`` (6 bytes).
* ``signature`` = the first 48 bits of SHA-256(``secret_key`` (32 bytes) + the
  whole frame from the magic byte through ``timestamp``).
* Replay protection: per stream ``(link_id, sysid, compid)`` the timestamp must
  grow; a stream seen for the first time is accepted only if its timestamp is at
  most one minute (6 000 000 units) behind the receiver's own timestamp, which is
  the newest of its clock and every timestamp it has accepted.
* MAVLink 1 frames cannot carry a signature.

The key is derived from a passphrase as MAVProxy's ``signing setup PASSPHRASE``
does it (``MAVProxy/modules/mavproxy_signing.py``: SHA-256 of the ASCII
passphrase), so a simulator or a GCS started with ``--signing-key-file FILE``
talks to a MAVProxy given the same passphrase.

Unlike pymavlink's ``check_signature``, :class:`SignatureVerifier` records a
stream's timestamp only after the signature is verified: a forged frame with a
far-future timestamp cannot lock the real sender out.
"""

from __future__ import annotations

import hashlib
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

SIGNING_EPOCH_UNIX_S: Final = 1_420_070_400
"""2015-01-01T00:00:00Z as Unix time, s: the origin of signing timestamps."""
TIMESTAMP_UNITS_PER_S: Final = 100_000
"""Signing timestamps count 10 µs units."""
NEW_STREAM_WINDOW: Final = 6_000_000
"""How far (one minute, in 10 µs units) a new stream may lag the receiver's timestamp."""
IFLAG_SIGNED: Final = 0x01
"""MAVLINK_IFLAG_SIGNED in a MAVLink 2 header's incompat_flags."""
SIGNATURE_LEN: Final = 13
"""Bytes after the CRC of a signed frame: link id, timestamp, signature."""
KEY_LEN: Final = 32
"""Bytes of a signing secret key."""
ENV_KEY: Final = "DELAYGCS_SIGNING_KEY"
"""Environment variable holding the passphrase (instead of ``--signing-key-file``)."""
ENV_KEY_FILE: Final = "DELAYGCS_SIGNING_KEY_FILE"
"""Environment variable holding the path of a passphrase file."""

_MAGIC_V2: Final = 0xFD
_HEADER_LEN_V2: Final = 10
_TS_STRUCT: Final = struct.Struct("<IH")

Verdict = Literal["ok", "unsigned", "bad_signature", "replay", "stale_timestamp", "malformed"]
"""Outcome of checking one frame: ``ok`` or the rejection reason counted for it."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key of a passphrase: SHA-256 of its ASCII bytes (as MAVProxy).

    Raises
    ------
    ValueError
        Empty, non-ASCII, or containing whitespace (MAVProxy takes the passphrase as
        one command-line word, so a key with spaces could not be set up there).
    """
    if not passphrase:
        raise ValueError("signing passphrase is empty")
    if not passphrase.isascii():
        raise ValueError("signing passphrase must be ASCII (MAVProxy hashes its ASCII bytes)")
    if any(c.isspace() for c in passphrase):
        raise ValueError("signing passphrase must be one word (no whitespace)")
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The secret key of the passphrase in ``path`` (surrounding whitespace stripped).

    Raises
    ------
    ValueError
        The file cannot be read or holds no valid passphrase; the message names it.
    """
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read signing key file {str(path)!r}: {exc}") from exc
    try:
        return key_from_passphrase(text.strip())
    except ValueError as exc:
        raise ValueError(f"signing key file {str(path)!r}: {exc}") from exc


def key_from_environment(
    key_file: str | os.PathLike[str] | None = None, environ: dict[str, str] | None = None
) -> bytes | None:
    """The key from ``key_file``, else ``DELAYGCS_SIGNING_KEY_FILE``, else ``DELAYGCS_SIGNING_KEY``.

    ``None`` when none of them is set (signing off).
    """
    env = dict(os.environ) if environ is None else environ
    if key_file is not None:
        return read_key_file(key_file)
    if env.get(ENV_KEY_FILE):
        return read_key_file(env[ENV_KEY_FILE])
    if env.get(ENV_KEY):
        try:
            return key_from_passphrase(env[ENV_KEY].strip())
        except ValueError as exc:
            raise ValueError(f"{ENV_KEY}: {exc}") from exc
    return None


def key_id(key: bytes) -> str:
    """A short public name of a key (8 hex digits of SHA-256 of the key), for status output.

    It identifies which key is in use without revealing it.
    """
    return hashlib.sha256(b"delaygcs-key-id" + key).hexdigest()[:8]


def signing_timestamp(unix_s: float) -> int:
    """Signing timestamp (10 µs units since 2015-01-01T00:00:00Z) of a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def is_signed(frame: bytes | bytearray) -> bool:
    """Whether a complete frame is a MAVLink 2 frame with the signed flag set."""
    return len(frame) > 2 and frame[0] == _MAGIC_V2 and bool(frame[2] & IFLAG_SIGNED)


def configure_outgoing(mav: Any, key: bytes | None, *, link_id: int = 0, now_unix_s: float) -> None:
    """Make a pymavlink ``MAVLink`` object sign what it packs with ``key`` (``None``: stop).

    pymavlink's packer appends link id, timestamp and signature and adds one to the
    timestamp per frame; :func:`advance_outgoing` keeps the timestamp on the clock.
    """
    if key is None:
        mav.signing.secret_key = None
        mav.signing.sign_outgoing = False
        return
    _check_key(key)
    if not 0 <= link_id <= 255:
        raise ValueError(f"link_id must be in 0..255, got {link_id}")
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    advance_outgoing(mav, now_unix_s)


def advance_outgoing(mav: Any, now_unix_s: float) -> None:
    """Move a signing pymavlink object's timestamp up to the clock (never back)."""
    mav.signing.timestamp = max(int(mav.signing.timestamp), signing_timestamp(now_unix_s))


def _check_key(key: bytes) -> None:
    if not isinstance(key, bytes | bytearray) or len(key) != KEY_LEN:
        raise ValueError(f"a signing key is {KEY_LEN} bytes")


@dataclass
class SignatureVerifier:
    """Checks incoming frames against one key, with the spec's replay protection.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.

    Attributes
    ----------
    counts : dict[str, int]
        Frames checked, by :data:`Verdict`.
    """

    key: bytes
    counts: dict[str, int] = field(default_factory=dict)
    _streams: dict[tuple[int, int, int], int] = field(default_factory=dict, repr=False)
    _timestamp: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        _check_key(self.key)
        self.key = bytes(self.key)

    @property
    def timestamp(self) -> int:
        """The newest timestamp accepted or seen on the clock, 10 µs units."""
        return self._timestamp

    def check(self, frame: bytes | bytearray, now_unix_s: float) -> Verdict:
        """Verdict on one complete frame received at ``now_unix_s``; counts it.

        A frame that is not signed is ``unsigned`` (MAVLink 1 included); a signed
        frame whose signature does not match is ``bad_signature``; a valid one
        whose timestamp does not grow on its stream is ``replay``, or
        ``stale_timestamp`` for a new stream more than a minute behind.
        """
        verdict = self._check(frame, now_unix_s)
        self.counts[verdict] = self.counts.get(verdict, 0) + 1
        return verdict

    def _check(self, frame: bytes | bytearray, now_unix_s: float) -> Verdict:
        self._timestamp = max(self._timestamp, signing_timestamp(now_unix_s))
        if not is_signed(frame):
            return "unsigned"
        if len(frame) < _HEADER_LEN_V2 + 2 + SIGNATURE_LEN:
            return "malformed"
        body = bytes(frame[:-6])
        if hashlib.sha256(self.key + body).digest()[:6] != bytes(frame[-6:]):
            return "bad_signature"
        link_id = frame[-SIGNATURE_LEN]
        lo, hi = _TS_STRUCT.unpack_from(frame, len(frame) - 12)
        ts = lo | (hi << 32)
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + NEW_STREAM_WINDOW < self._timestamp:
            return "stale_timestamp"
        self._streams[stream] = ts
        self._timestamp = max(self._timestamp, ts)
        return "ok"
