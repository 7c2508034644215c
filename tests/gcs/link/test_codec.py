"""Tests of gcs/link/codec.py, framing.py, builders.py and commands.py: round trips,
rejections with reasons, the fuzz invariant."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import events as ev
from gcs.link.codec import Decoded, MavlinkCodec
from gcs.link.commands import setpoint_type_mask
from gcs.link.framing import FrameSplitter, split_frames, verified_sysids
from gcs.link.tracker import VehicleTracker
from tests.helpers.link import (
    EACH_ROUND_TRIP,
    ROUND_TRIPS,
    M,
    event_header,
    heartbeat_event,
    pack_next,
    position_event,
)

PEER = ("127.0.0.1", 14555)
NAN = float("nan")


class Vehicle:
    """A vehicle-side pymavlink endpoint that packs frames (srcSystem=1 unless told)."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def pack(self, msg: Any, *, v1: bool = False) -> bytes:
        return pack_next(self.mav, msg, v1=v1)


def _one(codec: MavlinkCodec, data: bytes, rx: float = 100.0) -> Decoded:
    return codec.decode_datagram(data, rx_time_s=rx, peer=PEER)


# (message builder, expected event type, check of the event)


@pytest.mark.parametrize("fast_path", [True, False])
@EACH_ROUND_TRIP
def test_round_trip_every_event_type(
    name: str, make: Callable[[], Any], cls: type, check: Callable[[Any], bool], fast_path: bool
) -> None:
    veh = Vehicle(sysid=1, compid=1)
    veh.mav.seq = 42
    codec = MavlinkCodec(fast_path=fast_path)
    d = _one(codec, veh.pack(make()), rx=123.25)
    assert d.rejections == ()
    (e,) = d.events
    assert type(e) is cls
    assert (e.sysid, e.compid, e.seq, e.rx_time_s) == (1, 1, 42, 123.25)
    assert check(e), e
    assert d.nbytes_accepted == d.nbytes_in


@pytest.mark.parametrize("v1", [False, True])
def test_fast_path_and_pymavlink_path_agree(v1: bool) -> None:
    veh = Vehicle(sysid=7, compid=1)
    frames = [veh.pack(r[1](), v1=v1) for r in ROUND_TRIPS if not (v1 and r[1]().id > 255)]
    fast = MavlinkCodec(fast_path=True)
    slow = MavlinkCodec(fast_path=False)
    for f in frames:
        a, b = _one(fast, f), _one(slow, f)
        assert a.events == b.events and len(a.events) == 1


def test_mavlink1_frames_parse() -> None:
    veh = Vehicle(sysid=3)
    codec = MavlinkCodec()
    hb = veh.pack(M.heartbeat_encode(2, 3, 1, 4, 4, 3), v1=True)
    pos = veh.pack(M.local_position_ned_encode(10, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0), v1=True)
    assert hb[0] == 0xFE and pos[0] == 0xFE
    d = _one(codec, hb + pos)
    hb_event, pos_event = d.events
    assert isinstance(hb_event, ev.Heartbeat) and isinstance(pos_event, ev.LocalPositionNed)
    assert hb_event.mode_name == "GUIDED"


def test_several_frames_in_one_datagram_and_trimmed_v2_payload() -> None:
    veh = Vehicle()
    # all-zero trailing fields: MAVLink 2 trims them, the decoder must zero-pad
    zeros = veh.pack(M.local_position_ned_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert len(zeros) < 12 + 28
    frames = zeros + veh.pack(M.attitude_encode(1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    d = _one(MavlinkCodec(), frames)
    pos_event, att_event = d.events
    assert isinstance(pos_event, ev.LocalPositionNed) and isinstance(att_event, ev.Attitude)
    assert pos_event.pos_ned_m == (0.0, 0.0, 0.0)


def _bad_crc(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0x5A])


def _set_byte(frame: bytes, index: int, value: int) -> bytes:
    return frame[:index] + bytes([value]) + frame[index + 1 :]


def _unknown_msgid_frame() -> bytes:
    # a well-formed MAVLink 2 frame with a message id no dialect defines (0xABCDE)
    payload = b"\x01\x02\x03"
    header = bytes([0xFD, len(payload), 0, 0, 0, 1, 1, 0xDE, 0xBC, 0x0A])
    return header + payload + b"\x00\x00"


REJECTS: list[tuple[str, Callable[[Vehicle], bytes], str]] = [
    ("nan position", lambda v: v.pack(M.local_position_ned_encode(1, NAN, 0, 0, 0, 0, 0)),
     "invalid_value"),
    ("inf velocity", lambda v: v.pack(M.local_position_ned_encode(1, 0, 0, 0, math.inf, 0, 0)),
     "invalid_value"),
    ("nan attitude", lambda v: v.pack(M.attitude_encode(1, 0, NAN, 0, 0, 0, 0)), "invalid_value"),
    ("nan unmasked target",
     lambda v: v.pack(M.position_target_local_ned_encode(1, 1, 0x0DF8, NAN, 0, 0, 0, 0, 0, 0, 0,
                                                         0, 0, 0)), "invalid_value"),
    ("latitude 95 deg",
     lambda v: v.pack(M.global_position_int_encode(1, 950000000, 0, 0, 0, 0, 0, 0, 0)),
     "invalid_value"),
    ("bad crc", lambda v: _bad_crc(v.pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3))), "bad_crc"),
    ("bad crc slow path", lambda v: _bad_crc(v.pack(M.vibration_encode(1, 0, 0, 0, 0, 0, 0))),
     "bad_crc"),
    ("unknown msgid", lambda v: _unknown_msgid_frame(), "unknown_msgid"),
    ("unknown incompat flag",
     lambda v: _set_byte(v.pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3)), 2, 0x02),
     "bad_incompat_flags"),
    ("garbage", lambda v: b"hello world, not mavlink", "bad_prefix"),
    ("truncated", lambda v: v.pack(M.attitude_encode(1, 0.1, 0.2, 0.3, 1, 2, 3))[:15],
     "truncated"),
    ("empty", lambda v: b"", "empty"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "make", "reason"), REJECTS, ids=[r[0] for r in REJECTS])
def test_rejections_are_counted_with_a_reason(
    name: str, make: Callable[[Vehicle], bytes], reason: str
) -> None:
    codec = MavlinkCodec()
    data = make(Vehicle())
    d = _one(codec, data)
    assert d.events == ()
    assert [r.reason for r in d.rejections] == [reason]
    assert d.rejections[0].nbytes == len(data)
    stats = codec.peer_stats(PEER)
    assert stats.rejected == {reason: 1} and stats.frames_ok == 0


@pytest.mark.parametrize(("sysid", "reason"), [(0, "sysid_zero"), (255, "spoofed_own_sysid")])
def test_impossible_sysids_are_rejected(sysid: int, reason: str) -> None:
    codec = MavlinkCodec()
    d = _one(codec, Vehicle(sysid=sysid).pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3)))
    assert d.events == () and [r.reason for r in d.rejections] == [reason]
    assert codec.rejected_by_sysid(sysid) == {reason: 1}


def test_counters_are_per_peer_and_per_sysid() -> None:
    codec = MavlinkCodec()
    a, b = ("127.0.0.1", 1001), ("127.0.0.1", 1002)
    veh = Vehicle(sysid=9)
    good = veh.pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3))
    nan = veh.pack(M.local_position_ned_encode(1, NAN, 0, 0, 0, 0, 0))
    codec.decode_datagram(good, rx_time_s=1.0, peer=a)
    codec.decode_datagram(b"\x00junk", rx_time_s=1.0, peer=a)
    codec.decode_datagram(nan, rx_time_s=1.0, peer=b)
    codec.decode_datagram(_bad_crc(good), rx_time_s=1.0, peer=b)
    sa, sb = codec.peer_stats(a), codec.peer_stats(b)
    assert (sa.frames_ok, dict(sa.rejected), sa.sysids) == (1, {"bad_prefix": 1}, {9})
    assert (sb.frames_ok, dict(sb.rejected)) == (0, {"invalid_value": 1, "bad_crc": 1})
    # only the CRC-checked NaN frame is charged to sysid 9; a bad CRC's header is not trusted
    assert codec.rejected_by_sysid(9) == {"invalid_value": 1}
    assert codec.peers() == ["127.0.0.1:1001", "127.0.0.1:1002"]


def test_tracker_keeps_last_good_state_when_absurd_values_arrive() -> None:
    codec, tracker, veh = MavlinkCodec(), VehicleTracker(), Vehicle(sysid=4)
    good = veh.pack(M.local_position_ned_encode(1000, 1.0, 2.0, -5.0, 0.0, 0.0, 0.0))
    bad = [
        veh.pack(M.local_position_ned_encode(2000, NAN, 2.0, -5.0, 0.0, 0.0, 0.0)),
        veh.pack(M.local_position_ned_encode(2100, 1.0, math.inf, -5.0, 0.0, 0.0, 0.0)),
        Vehicle(sysid=0).pack(M.local_position_ned_encode(2200, 9.0, 9.0, 9.0, 0.0, 0.0, 0.0)),
        _bad_crc(veh.pack(M.local_position_ned_encode(2300, 9.0, 9.0, 9.0, 0.0, 0.0, 0.0))),
    ]
    for i, data in enumerate([good, *bad]):
        tracker.ingest_all(_one(codec, data, rx=10.0 + i).events)
    snap = tracker.snapshot(4, now_s=20.0)
    np.testing.assert_array_equal(snap.pos_ned_m, [1.0, 2.0, -5.0])
    assert snap.state_time_boot_ms == 1000
    assert codec.peer_stats(PEER).rejected_total == 4
    assert tracker.sysids() == [4]


def test_signed_frames_decode_through_pymavlink() -> None:
    veh = Vehicle(sysid=2)
    veh.mav.signing.secret_key = bytes(range(32))
    veh.mav.signing.sign_outgoing = True
    veh.mav.signing.timestamp = 1
    frame = veh.pack(M.local_position_ned_encode(5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert frame[2] & 0x01
    d = _one(MavlinkCodec(), frame)
    assert [type(e) for e in d.events] == [ev.LocalPositionNed]


# --------------------------------------------------------------------------- framing
def test_stream_split_at_every_boundary_gives_the_same_events() -> None:
    rng = np.random.default_rng(5)
    veh = Vehicle()
    frames = [veh.pack(r[1]()) for r in ROUND_TRIPS] * 3
    stream = b"".join(frames)
    reference = MavlinkCodec()
    expected = [_one(reference, f).events[0] for f in frames]
    codec = MavlinkCodec()
    cuts = np.sort(rng.choice(np.arange(1, len(stream)), size=40, replace=False))
    got: list[ev.TelemetryEvent] = []
    for a, b in zip([0, *cuts.tolist()], [*cuts.tolist(), len(stream)], strict=True):
        got.extend(codec.decode_stream(stream[a:b], rx_time_s=100.0, peer=PEER).events)
    assert got == expected


def test_frame_splitter_holds_partial_frames() -> None:
    frame = Vehicle().pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3))
    sp = FrameSplitter()
    assert sp.feed(b"xx" + frame[:5]) == [(b"xx", False)]
    assert sp.pending == 5
    assert sp.feed(frame[5:] + frame) == [(frame, True), (frame, True)]
    assert sp.pending == 0


def test_verified_sysids_ignores_corrupt_and_impossible_frames() -> None:
    f1 = Vehicle(sysid=1).pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3))
    f2 = Vehicle(sysid=2).pack(M.heartbeat_encode(2, 12, 1, 0, 4, 3))
    f255 = Vehicle(sysid=255).pack(M.heartbeat_encode(6, 8, 0, 0, 4, 3))
    assert verified_sysids(f1 + b"zz" + f2) == {1, 2}
    assert verified_sysids(_bad_crc(f1) + f255) == set()


# --------------------------------------------------------------------------- fuzz
def _valid_frames() -> list[bytes]:
    out = []
    for sysid in (1, 2):
        veh = Vehicle(sysid=sysid)
        for r in ROUND_TRIPS:
            out.append(veh.pack(r[1]()))
            if r[1]().id < 256:
                out.append(veh.pack(r[1](), v1=True))
    return out


VALID = _valid_frames()


def _check_invariant(codec: MavlinkCodec, data: bytes) -> tuple[int, int]:
    d = codec.decode_datagram(data, rx_time_s=5.0, peer=PEER)
    assert d.nbytes_in == len(data)
    assert d.nbytes_accepted + sum(r.nbytes for r in d.rejections) == len(data)
    assert len(d.events) + len(d.rejections) >= 1
    for e in d.events:
        assert isinstance(e, ev.TelemetryEvent)
        assert 1 <= e.sysid <= 254
        for name in ("pos_ned_m", "vel_ned_m_s", "rpy_rad"):
            v = getattr(e, name, None)
            if v is not None:
                assert all(math.isfinite(x) for x in v)
    return len(d.events), len(d.rejections)


def _mutate(rng: np.random.Generator, data: bytes) -> bytes:
    kind = int(rng.integers(6))
    b = bytearray(data)
    if kind == 0:  # flip 1-3 bits
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # truncate
        b = b[: int(rng.integers(len(b)))]
    elif kind == 2:  # wrong CRC
        b[-1] ^= int(rng.integers(1, 256))
    elif kind == 3:  # prepend/append garbage
        junk = rng.integers(0, 256, size=int(rng.integers(1, 20))).astype(np.uint8).tobytes()
        b = bytearray(junk) + b if rng.random() < 0.5 else b + bytearray(junk)
    elif kind == 4:  # random bytes
        size = int(rng.integers(0, 300))
        b = bytearray(rng.integers(0, 256, size=size).astype(np.uint8).tobytes())
    else:  # overwrite the length byte
        if len(b) > 1:
            b[1] = int(rng.integers(256))
    return bytes(b)


def test_fuzz_20000_mutated_datagrams_are_all_accounted_for() -> None:
    rng = np.random.default_rng(20261214)
    codec = MavlinkCodec()
    n_events = n_rejected = 0
    n = 20_000
    for _ in range(n):
        picks = rng.integers(len(VALID), size=int(rng.integers(1, 4)))
        base = b"".join(VALID[int(i)] for i in picks)
        e, r = _check_invariant(codec, _mutate(rng, base))
        n_events += e
        n_rejected += r
    stats = codec.peer_stats(PEER)
    assert stats.datagrams == n
    assert stats.frames_ok == n_events and stats.rejected_total == n_rejected
    assert n_events > 1000 and n_rejected > 5000  # both branches were exercised
    assert {"bad_crc", "truncated", "bad_prefix"} <= set(stats.rejected)


_datagram = st.one_of(
    st.binary(max_size=300),
    st.tuples(st.sampled_from(VALID), st.integers(0, 10_000), st.integers(0, 7)).map(
        lambda t: (
            t[0][: t[1] % (len(t[0]) + 1)]
            + bytes([t[0][t[1] % len(t[0])] ^ (1 << t[2])])
            + t[0][t[1] % len(t[0]) + 1 :]
        )
    ),
    st.lists(st.sampled_from(VALID), min_size=1, max_size=3).map(b"".join),
    st.tuples(st.binary(max_size=20), st.sampled_from(VALID), st.binary(max_size=20)).map(
        lambda t: t[0] + t[1] + t[2]
    ),
)


@settings(max_examples=250, deadline=None, database=None)
@given(st.lists(_datagram, min_size=40, max_size=60))
def test_fuzz_hypothesis_parse_or_count(datagrams: list[bytes]) -> None:
    # 250 examples x >= 40 datagrams = >= 10 000 datagrams
    codec = MavlinkCodec()
    total_e = total_r = 0
    for data in datagrams:
        e, r = _check_invariant(codec, data)
        total_e += e
        total_r += r
    stats = codec.peer_stats(PEER)
    assert stats.frames_ok == total_e and stats.rejected_total == total_r
    assert stats.datagrams == len(datagrams)


def test_split_frames_covers_the_input() -> None:
    rng = np.random.default_rng(1)
    for _ in range(2000):
        data = rng.integers(0, 256, size=int(rng.integers(0, 200))).astype(np.uint8).tobytes()
        spans, rest = split_frames(data)
        pos = 0
        for a, b, _ in spans:
            assert a == pos and b > a
            pos = b
        assert pos == rest <= len(data)


# --------------------------------------------------------------------------- encoders
def _vehicle_parse(data: bytes) -> Any:
    parser = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = parser.parse_buffer(data)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def test_gcs_heartbeat_identity_and_sequence() -> None:
    codec = MavlinkCodec()
    m1 = _vehicle_parse(codec.heartbeat())
    m2 = _vehicle_parse(codec.heartbeat())
    assert m1.get_type() == "HEARTBEAT"
    assert (m1.type, m1.autopilot) == (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID)
    assert (m1.get_srcSystem(), m1.get_srcComponent()) == (255, 190)
    assert (m2.get_seq() - m1.get_seq()) % 256 == 1


@pytest.mark.parametrize(
    ("kwargs", "mask"),
    [
        ({"pos_ned_m": (1.0, 2.0, -3.0)}, 0x0DF8),
        ({"vel_ned_m_s": (1.0, 0.0, 0.0)}, 0x0DC7),
        ({"pos_ned_m": (1.0, 2.0, -3.0), "vel_ned_m_s": (0.5, 0.0, 0.0)}, 0x0DC0),
        ({"pos_ned_m": (1.0, 2.0, -3.0), "yaw_rad": 1.0}, 0x09F8),  # MAVSDK's set_position_ned
        ({"pos_ned_m": (0, 0, 0), "vel_ned_m_s": (0, 0, 0), "acc_ned_m_s2": (0, 0, 1)}, 0x0C00),
    ],
)
def test_setpoint_type_mask_and_values(kwargs: dict[str, Any], mask: int) -> None:
    codec = MavlinkCodec()
    m = _vehicle_parse(codec.set_position_target_local_ned(3, time_boot_ms=777, **kwargs))
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (m.type_mask, m.coordinate_frame, m.target_system) == (mask, 1, 3)
    assert m.time_boot_ms == 777
    if "pos_ned_m" in kwargs:
        assert (m.x, m.y, m.z) == pytest.approx(kwargs["pos_ned_m"])
    if "vel_ned_m_s" in kwargs:
        assert (m.vx, m.vy, m.vz) == pytest.approx(kwargs["vel_ned_m_s"])


def test_setpoint_validation() -> None:
    codec = MavlinkCodec()
    with pytest.raises(ValueError, match="at least one"):
        codec.set_position_target_local_ned(1, time_boot_ms=0)
    with pytest.raises(ValueError, match="pos_ned_m"):
        codec.set_position_target_local_ned(1, time_boot_ms=0, pos_ned_m=(NAN, 0, 0))
    with pytest.raises(ValueError, match="at least one"):
        setpoint_type_mask(pos=False, vel=False, acc=False)


def test_command_encoders() -> None:
    codec = MavlinkCodec()
    m = _vehicle_parse(codec.arm(1, True))
    assert (m.command, m.param1, m.target_system) == (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1)
    m = _vehicle_parse(codec.set_message_interval(1, 32, 50.0))
    assert (m.command, m.param1, m.param2) == (511, 32, pytest.approx(20_000))
    m = _vehicle_parse(codec.set_message_interval(1, 32, 0.0))
    assert m.param2 == -1
    m = _vehicle_parse(codec.request_message(1, 242))
    assert (m.command, m.param1) == (512, 242)
    m = _vehicle_parse(codec.command_int(1, 192, x=473977420, y=85455940, z=20.0))
    assert (m.get_type(), m.command, m.x, m.y, m.z) == ("COMMAND_INT", 192, 473977420, 85455940, 20)
    m = _vehicle_parse(codec.set_mode(1, *ev.encode_mode(12, "OFFBOARD")))
    assert (m.get_type(), m.base_mode, m.custom_mode) == ("SET_MODE", 1, 393216)
    m = _vehicle_parse(codec.do_set_mode(1, *ev.encode_mode(12, "AUTO.LAND")))
    assert (m.command, m.param1, m.param2, m.param3) == (176, 1, 4, 6)
    m = _vehicle_parse(codec.do_set_mode(1, *ev.encode_mode(3, "GUIDED")))
    assert (m.param1, m.param2) == (1, 4)
    m = _vehicle_parse(codec.takeoff(1, 10.0))
    assert (m.command, m.param7) == (22, 10.0)
    m = _vehicle_parse(codec.param_set(1, "SIM_LAT_UP_MS", 200.0))
    assert (m.get_type(), m.param_id, m.param_value, m.param_type) == (
        "PARAM_SET",
        "SIM_LAT_UP_MS",
        200.0,
        9,
    )
    m = _vehicle_parse(codec.param_request_read(1, "SIM_LAT_UP_MS"))
    assert (m.param_id, m.param_index) == ("SIM_LAT_UP_MS", -1)
    m = _vehicle_parse(codec.param_request_list(1))
    assert m.get_type() == "PARAM_REQUEST_LIST"
    data, ts1 = codec.timesync_request(1_700_000_000.25)
    m = _vehicle_parse(data)
    assert (m.tc1, m.ts1) == (0, ts1)
    assert abs(ts1 - 1_700_000_000_250_000_000) < 1_000  # float64 seconds: ~0.2 µs resolution
    with pytest.raises(ValueError):
        codec.param_set(1, "A_NAME_LONGER_THAN_16", 1.0)
    with pytest.raises(ValueError):
        codec.command_long(1, 400, [0.0] * 8)


def test_our_own_frames_come_back_as_spoofed() -> None:
    """A GCS that hears itself (a loop in the network) must not track itself."""
    codec = MavlinkCodec()
    d = _one(codec, codec.heartbeat())
    assert [r.reason for r in d.rejections] == ["spoofed_own_sysid"]


@pytest.mark.parametrize(
    ("autopilot", "mav_type", "base", "custom", "name"),
    [
        (12, 2, 1, 6 << 16, "OFFBOARD"),
        (12, 2, 1, 3 << 16, "POSCTL"),
        (12, 2, 1, (4 << 16) | (6 << 24), "AUTO.LAND"),
        (12, 2, 1, (4 << 16) | (3 << 24), "AUTO.LOITER"),
        (3, 2, 1, 4, "GUIDED"),
        (3, 2, 1, 5, "LOITER"),
        (3, 2, 1, 9, "LAND"),
        (3, 2, 1, 17, "BRAKE"),
        (3, 2, 1, 0, "STABILIZE"),
        (3, 2, 1, 3, "AUTO"),
        (3, 2, 1, 6, "RTL"),
        (3, 2, 1, 99, "CUSTOM_99"),
        (3, 2, 0, 4, "BASE_0"),
        (3, 1, 1, 4, "CUSTOM_4"),  # ArduPlane's numbers are not ArduCopter's
    ],
)
def test_mode_decoding_and_encoding(
    autopilot: int, mav_type: int, base: int, custom: int, name: str
) -> None:
    assert ev.decode_mode(autopilot, mav_type, base, custom) == name
    if not name.startswith(("CUSTOM", "BASE")):
        assert ev.encode_mode(autopilot, name) == (1, custom)


def test_event_constructors_validate() -> None:
    with pytest.raises(ValueError, match="sysid"):
        heartbeat_event(event_header(sysid=0))
    with pytest.raises(ValueError, match="pos_ned_m"):
        position_event(event_header(), 0, (0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reason"):
        ev.Rejection(peer="x", reason="because", nbytes=1)
    with pytest.raises(ValueError, match="unknown mode"):
        ev.encode_mode(12, "GUIDED")
