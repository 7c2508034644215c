"""MavlinkCodec with a signing key: accepts only frames signed with it, signs what it packs.

Sans-I/O (bytes in, events out, a fake clock), with pymavlink's own signing
(``MAVLink.signing``) as the independent other side: pymavlink-signed frames
decode here, and ours verify in pymavlink.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import signing
from gcs.link.codec import SIGNING_REJECT_REASONS, Decoded, MavlinkCodec
from gcs.link.framing import GCS_SYSID, verified_sysids
from gcs.link.signing import SignatureVerifier
from gcs.link.tracker import TrackerConfig, VehicleTracker
from tests.helpers.link import EACH_ROUND_TRIP, ROUND_TRIPS, pack_next

PEER = ("127.0.0.1", 14_556)
NOW = 1_765_000_000.0  # Unix s, 2025
KEY = signing.key_from_passphrase("correct-horse")
OTHER = signing.key_from_passphrase("battery-staple")
M = mavlink2.MAVLink(None, 1, 1)  # *_encode helpers only


class Sender:
    """A vehicle-side pymavlink packer; signs with ``key`` (None: unsigned)."""

    def __init__(
        self, key: bytes | None, *, sysid: int = 1, compid: int = 1, now: float = NOW
    ) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            signing.configure_outgoing(self.mav, key, now_unix_s=now)

    def pack(self, msg: Any, *, v1: bool = False) -> bytes:
        return pack_next(self.mav, msg, v1=v1)


class FakeClock:
    def __init__(self, t: float = NOW) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _codec(key: bytes | None = KEY, **kw: Any) -> MavlinkCodec:
    return MavlinkCodec(signing_key=key, signing_clock=FakeClock(), **kw)


def _decode(codec: MavlinkCodec, data: bytes, rx: float = NOW) -> Decoded:
    d = codec.decode_datagram(data, rx_time_s=rx, peer=PEER)
    assert d.nbytes_accepted + sum(r.nbytes for r in d.rejections) == len(data)
    return d


def _position(sender: Sender, t_ms: int, pos: tuple[float, float, float]) -> bytes:
    return sender.pack(M.local_position_ned_encode(t_ms, *pos, 0.0, 0.0, 0.0))


# ------------------------------------------------------------------ accepted
@pytest.mark.parametrize("fast_path", [True, False])
@EACH_ROUND_TRIP
def test_signed_frames_decode_as_their_unsigned_twins(
    name: str, make: Callable[[], Any], cls: type, check: Callable[[Any], bool], fast_path: bool
) -> None:
    signed = _decode(_codec(fast_path=fast_path), Sender(KEY).pack(make()))
    plain = _decode(MavlinkCodec(fast_path=fast_path), Sender(None).pack(make()))
    assert signed.rejections == () and len(signed.events) == 1, signed.rejections
    (e,) = signed.events
    assert isinstance(e, cls) and check(e), e
    assert e == plain.events[0]  # same seq 0, same rx time: identical events
    assert signed.verified_frames == (Sender(KEY).pack(make()),)


def test_fast_and_slow_paths_agree_on_signed_frames() -> None:
    sender = Sender(KEY)
    frames = [sender.pack(r[1]()) for r in ROUND_TRIPS]
    fast, slow = _codec(fast_path=True), _codec(fast_path=False)
    for f in frames:
        assert _decode(fast, f).events == _decode(slow, f).events


def test_status_of_a_signed_vehicle() -> None:
    codec = _codec()
    sender = Sender(KEY)
    for i in range(5):
        assert _decode(codec, _position(sender, 1000 + i, (1.0, 2.0, -3.0)), NOW + i).events
    st = codec.signing_status(1)
    assert st.enabled and st.key_id == signing.key_id(KEY) and st.vehicle_signed
    assert st.frames_verified == 5 and st.last_accepted_signed is True
    assert dict(st.rejected) == dict.fromkeys(SIGNING_REJECT_REASONS, 0)
    assert codec.signing and codec.signing_key_id == signing.key_id(KEY)
    assert KEY.hex() not in repr(st)


# ------------------------------------------------------------------ rejected
def _stale_sender() -> Sender:
    return Sender(KEY, now=NOW - 120.0)  # a new stream two minutes behind our clock


@pytest.mark.parametrize(
    ("what", "make_sender", "reason"),
    [
        ("unsigned", lambda: Sender(None), "unsigned"),
        ("wrong key", lambda: Sender(OTHER), "bad_signature"),
        ("stale new stream", _stale_sender, "stale_timestamp"),
    ],
)
@pytest.mark.parametrize("fast_path", [True, False])
def test_rejections_are_counted_and_change_nothing(
    what: str, make_sender: Callable[[], Sender], reason: str, fast_path: bool
) -> None:
    codec, tracker = _codec(fast_path=fast_path), VehicleTracker()
    sender = make_sender()
    for data in (
        sender.pack(M.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4, 3)),
        _position(sender, 1000, (5.0, 5.0, -5.0)),
    ):
        d = _decode(codec, data)
        assert d.events == () and d.verified_frames == (), what
        assert [(r.reason, r.sysid) for r in d.rejections] == [(reason, 1)], what
        tracker.ingest_all(d.events)
    assert tracker.sysids() == []  # never seen as a vehicle
    st = codec.signing_status(1)
    assert st.rejected[reason] == 2 and st.frames_verified == 0
    assert st.last_accepted_signed is None and not st.vehicle_signed
    assert codec.rejected_by_sysid(1) == {reason: 2}
    assert codec.peer_stats(PEER).rejected == {reason: 2}


def test_unsigned_mavlink1_is_rejected() -> None:
    d = _decode(_codec(), Sender(None).pack(M.heartbeat_encode(2, 12, 0, 0, 4, 3), v1=True))
    assert [r.reason for r in d.rejections] == ["unsigned"]


def test_replay_is_rejected_and_does_not_move_the_state() -> None:
    """A captured frame resent later: the tracker alone would take it (a 'reboot')."""
    jump_ms = TrackerConfig().reboot_jump_ms
    sender = Sender(KEY)
    captured = _position(sender, 1000, (1.0, 1.0, -10.0))
    newer = _position(sender, 1000 + jump_ms + 5000, (7.0, 7.0, -10.0))

    def run(codec: MavlinkCodec) -> tuple[list[float], list[str]]:
        tracker = VehicleTracker()
        reasons: list[str] = []
        for i, data in enumerate((captured, newer, captured)):
            d = _decode(codec, data, NOW + 0.1 * i)
            tracker.ingest_all(d.events)
            reasons += [r.reason for r in d.rejections]
        snap = tracker.snapshot(1, NOW + 1.0)
        assert snap.pos_ned_m is not None
        return snap.pos_ned_m.tolist(), reasons

    assert run(_codec()) == ([7.0, 7.0, -10.0], ["replay"])
    # without signing one replayed frame is no reboot either: a clock that goes back is
    # believed only after a run of samples of it (gcs.link.tracker (d))
    assert run(MavlinkCodec()) == ([7.0, 7.0, -10.0], [])
    codec = _codec()
    run(codec)
    assert codec.signing_status(1).rejected["replay"] == 1


def test_a_corrupted_signed_frame_is_a_bad_crc_and_does_not_burn_the_stream() -> None:
    codec = _codec()
    sender = Sender(KEY)
    good = _position(sender, 1000, (1.0, 2.0, -3.0))
    bad = bytearray(good)
    bad[12] ^= 0x40  # a payload bit
    assert [r.reason for r in _decode(codec, bytes(bad)).rejections] == ["bad_crc"]
    assert len(_decode(codec, good).events) == 1  # same timestamp, still accepted


def test_a_forged_signature_on_a_valid_crc_is_bad_signature() -> None:
    frame = bytearray(_position(Sender(KEY), 1000, (1.0, 2.0, -3.0)))
    frame[-1] ^= 0x01  # the signature's last byte: the CRC still checks
    d = _decode(_codec(), bytes(frame))
    assert [(r.reason, r.sysid) for r in d.rejections] == [("bad_signature", 1)]


def test_a_signed_ground_station_frame_is_verified_but_not_telemetry() -> None:
    """MAVProxy with the key (sysid 255): verified (a router may forward it), not an event."""
    mavproxy = Sender(KEY, sysid=GCS_SYSID, compid=230)
    frame = mavproxy.pack(M.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    junk = b"\x00\x01"
    d = _decode(_codec(), junk + frame + Sender(None).pack(M.heartbeat_encode(6, 8, 0, 0, 4, 3)))
    assert d.verified_frames == (frame,)
    assert [r.reason for r in d.rejections] == ["bad_prefix", "spoofed_own_sysid", "unsigned"]


def test_signed_frames_in_one_datagram_and_one_stream_each() -> None:
    codec = _codec()
    a, b = Sender(KEY, sysid=1), Sender(KEY, sysid=2)
    data = _position(a, 10, (1.0, 0.0, 0.0)) + _position(b, 10, (2.0, 0.0, 0.0))
    assert [e.sysid for e in _decode(codec, data).events] == [1, 2]
    d = codec.decode_stream(_position(a, 20, (1.0, 0.0, 0.0)), rx_time_s=NOW, peer="tcp")
    assert len(d.events) == 1 and len(d.verified_frames) == 1


def test_without_a_key_signed_frames_pass_unverified() -> None:
    codec = MavlinkCodec()
    assert len(_decode(codec, _position(Sender(OTHER), 1, (0.0, 0.0, 0.0))).events) == 1
    st = codec.signing_status(1)
    assert not st.enabled and st.key_id is None and st.last_accepted_signed is True
    assert not st.vehicle_signed and st.frames_verified == 0
    assert _decode(codec, _position(Sender(None), 2, (0.0, 0.0, 0.0))).verified_frames == ()
    assert codec.signing_status(1).last_accepted_signed is False


# ------------------------------------------------------------------ routes
def test_verified_sysids_with_a_verifier_needs_the_signature() -> None:
    ver = SignatureVerifier(KEY)
    signed = _position(Sender(KEY, sysid=3), 1, (0.0, 0.0, 0.0))
    assert (
        verified_sysids(
            _position(Sender(None, sysid=4), 1, (0, 0, 0)), verifier=ver, now_unix_s=NOW
        )
        == set()
    )
    assert (
        verified_sysids(
            _position(Sender(OTHER, sysid=4), 1, (0, 0, 0)), verifier=ver, now_unix_s=NOW
        )
        == set()
    )
    assert verified_sysids(signed, verifier=ver, now_unix_s=NOW) == {3}
    assert verified_sysids(signed, verifier=ver, now_unix_s=NOW) == set()  # replayed
    assert verified_sysids(signed) == {3}  # no verifier: the CRC is enough


# ------------------------------------------------------------------ outgoing
def _pymavlink_receiver(key: bytes) -> Any:
    rx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx.signing.secret_key = key  # what MAVLink.setup_signing() sets, minus the file writes
    rx.signing.sign_outgoing = False
    rx.robust_parsing = True
    return rx


def test_everything_packed_is_signed_and_pymavlink_verifies_it() -> None:
    clock = FakeClock()
    codec = MavlinkCodec(signing_key=KEY, signing_clock=clock)
    frames = [
        codec.heartbeat(),
        codec.arm(1, True),
        codec.set_position_target_local_ned(1, time_boot_ms=5, pos_ned_m=(1.0, 2.0, -3.0)),
        codec.timesync_request(NOW)[0],
    ]
    assert all(signing.is_signed(f) for f in frames)
    good, wrong = _pymavlink_receiver(KEY), _pymavlink_receiver(OTHER)
    got = [good.parse_buffer(f)[0] for f in frames]
    assert [m.get_type() for m in got] == [
        "HEARTBEAT",
        "COMMAND_LONG",
        "SET_POSITION_TARGET_LOCAL_NED",
        "TIMESYNC",
    ]
    assert all(m._signed for m in got)
    assert [m.get_type() for f in frames for m in wrong.parse_buffer(f) or []] == ["BAD_DATA"] * 4
    # our own verifier agrees, frame by frame (one stream, growing timestamps)
    ver = SignatureVerifier(KEY)
    assert [ver.check(f, NOW) for f in frames] == ["ok"] * 4


def test_outgoing_timestamp_follows_the_clock() -> None:
    clock = FakeClock()
    codec = MavlinkCodec(signing_key=KEY, signing_clock=clock)

    def ts(frame: bytes) -> int:
        return int.from_bytes(frame[-12:-6], "little")

    first = ts(codec.heartbeat())
    assert first == signing.signing_timestamp(NOW)
    assert ts(codec.heartbeat()) == first + 1  # same clock: +1 per frame (pymavlink)
    clock.t = NOW + 10.0
    assert ts(codec.heartbeat()) == signing.signing_timestamp(NOW + 10.0)
    clock.t = NOW  # the clock going back never moves the timestamp back
    assert ts(codec.heartbeat()) == signing.signing_timestamp(NOW + 10.0) + 1
    explicit = codec.pack(codec._tx.heartbeat_encode(6, 8, 0, 0, 4), now_unix_s=NOW + 20.0)
    assert ts(explicit) == signing.signing_timestamp(NOW + 20.0)


def test_a_signing_codec_refuses_mavlink1() -> None:
    codec = _codec()
    with pytest.raises(ValueError, match="MAVLink 1"):
        codec.pack(codec._tx.heartbeat_encode(6, 8, 0, 0, 4), force_mavlink1=True)


def test_our_own_frames_loop_back_as_spoofed_not_as_replays_of_a_vehicle() -> None:
    codec = _codec()
    d = _decode(codec, codec.heartbeat())
    assert [r.reason for r in d.rejections] == ["spoofed_own_sysid"]


@pytest.mark.parametrize("codec_key", [None, KEY])
def test_setup_signing_carries_the_key_and_timestamp_as_mavproxy(codec_key: bytes | None) -> None:
    codec = _codec(codec_key)
    frame = codec.setup_signing(1, KEY, now_unix_s=NOW)
    assert signing.is_signed(frame) == (codec_key is not None)
    rx = mavlink2.MAVLink(None)
    (msg,) = rx.parse_buffer(frame)
    assert msg.get_type() == "SETUP_SIGNING"
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert bytes(msg.secret_key) == KEY
    assert msg.initial_timestamp == signing.signing_timestamp(NOW)
    with pytest.raises(ValueError, match="32 bytes"):
        codec.setup_signing(1, b"short", now_unix_s=NOW)
