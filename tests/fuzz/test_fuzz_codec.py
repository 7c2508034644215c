"""Fuzz the GCS's MAVLink input: codec (bytes -> events) and tracker (events -> state).

Invariant (issue 8, acceptance 1): nothing raises; every datagram is parsed
into typed events or counted as rejected with a reason, byte for byte
(``nbytes_accepted + sum(rejection.nbytes) == len(datagram)``), and the
codec's counters add up (``frames_ok + rejected_total`` == events + rejections
handed out); no absurd value reaches the tracker's state. Generators:
:mod:`bench.fuzz_long` (the same code runs 10^6 datagrams under ``make fuzz``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from bench.fuzz_long import FrameSource, fuzz_gcs, mutate
from gcs.link import events as ev
from gcs.link.codec import Decoded, MavlinkCodec
from gcs.link.framing import GCS_SYSID
from gcs.link.tracker import TrackerConfig, VehicleTracker

PEER = ("127.0.0.1", 14_551)
REBOOT_JUMP_MS = TrackerConfig().reboot_jump_ms
MAX_REORDER_S = TrackerConfig().max_reorder_s
T0_UNIX = 1_765_000_000.0
ENC = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
REASONS = {
    "bad_crc",
    "bad_prefix",
    "truncated",
    "sysid_zero",
    "spoofed_own_sysid",
    "invalid_value",
    "unknown_msgid",
}


def _decode_checked(codec: MavlinkCodec, data: bytes, rx: float) -> Decoded:
    d = codec.decode_datagram(data, rx_time_s=rx, peer=PEER)
    assert d.nbytes_in == len(data)
    assert d.nbytes_accepted + sum(r.nbytes for r in d.rejections) == len(data)
    assert len(d.events) + len(d.rejections) >= 1
    assert all(r.reason for r in d.rejections)
    for e in d.events:
        assert isinstance(e, ev.TelemetryEvent)
        assert 1 <= e.sysid <= 254 and e.sysid != GCS_SYSID
        for name in ("pos_ned_m", "vel_ned_m_s", "rpy_rad", "rates_frd_rad_s"):
            v = getattr(e, name, None)
            if v is not None:
                assert all(math.isfinite(x) for x in v)
    return d


# ------------------------------------------------------------------ seeded mutation
def test_seeded_mutation_12000_datagrams_are_all_accounted_for() -> None:
    out = fuzz_gcs(12_000, np.random.default_rng(20261214))
    assert out["datagrams_counted"] == out["sent"] == 12_000
    assert out["frames_ok"] == out["events"]
    assert out["rejected_total"] == out["rejected"]
    # every branch exercised: valid frames flow, each corruption kind is caught
    assert out["events"] > 10_000
    assert set(out["rejected_by_reason"]) >= REASONS
    assert out["tracker_vehicles"] == 3  # sysids 1, 2, 3; never 0 or 255


# ------------------------------------------------------------------ hypothesis
_SOURCE = FrameSource()
_floats = st.one_of(
    st.floats(width=32, allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0]),
)


@st.composite
def _frames(draw: st.DrawFn) -> bytes:
    """A valid frame, MAVLink 1 or 2, any sender, values possibly absurd."""
    t_ms = draw(st.sampled_from([0, 1000, 123_456, 0xFFFFFFFF]) | st.integers(0, 0xFFFFFFFF))
    x, y, z, vx = (draw(_floats) for _ in range(4))
    which = draw(st.integers(0, 4))
    msg: Any
    if which == 0:
        msg = ENC.local_position_ned_encode(t_ms, x, y, z, vx, 0.0, 0.0)
    elif which == 1:
        msg = ENC.attitude_encode(t_ms, x, y, z, vx, 0.0, 0.0)
    elif which == 2:
        lat = draw(st.integers(-(2**31), 2**31 - 1))
        msg = ENC.global_position_int_encode(t_ms, lat, 0, 0, 0, 0, 0, 0, 0)
    elif which == 3:
        msg = ENC.heartbeat_encode(
            2, 12, draw(st.integers(0, 255)), draw(st.integers(0, 2**32 - 1)), 4, 3
        )
    else:
        msg = ENC.system_time_encode(draw(st.integers(0, 2**64 - 1)), t_ms)
    sysid = draw(st.sampled_from(_SOURCE.sysids))
    return _SOURCE.pack(msg, sysid, v1=draw(st.booleans()))


@st.composite
def _datagrams(draw: st.DrawFn) -> bytes:
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(st.binary(max_size=400))
    frames = draw(st.lists(_frames(), min_size=1, max_size=3))
    if kind == 1:  # valid, possibly absurd, v1/v2 mixed
        return b"".join(frames)
    if kind == 2:  # bit flip
        flipped = bytearray(b"".join(frames))
        i = draw(st.integers(0, len(flipped) - 1))
        flipped[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(flipped)
    if kind == 3:  # truncated
        data = b"".join(frames)
        return data[: draw(st.integers(0, len(data) - 1))]
    seed = draw(st.integers(0, 2**32 - 1))  # the seeded mutator (wrong CRC, length, magic ...)
    return mutate(np.random.default_rng(seed), b"".join(frames))


@settings(max_examples=100, deadline=None, database=None)
@given(st.lists(_datagrams(), min_size=25, max_size=30))
def test_hypothesis_datagrams_parse_or_count(datagrams: list[bytes]) -> None:
    # 100 examples x >= 25 datagrams = >= 2 500 datagrams (plus 12 000 seeded above)
    codec = MavlinkCodec()
    tracker = VehicleTracker()
    n_e = n_r = 0
    for i, data in enumerate(datagrams):
        d = _decode_checked(codec, data, T0_UNIX + 0.01 * i)
        tracker.ingest_all(d.events)
        n_e += len(d.events)
        n_r += len(d.rejections)
    stats = codec.peer_stats(PEER)
    assert stats.datagrams == len(datagrams)
    assert stats.frames_ok == n_e and stats.rejected_total == n_r
    assert not {0, GCS_SYSID} & set(tracker.sysids())
    for snap in tracker.snapshots(T0_UNIX + 1.0):
        for v in (snap.pos_ned_m, snap.vel_ned_m_s, snap.rpy_rad):
            assert v is None or bool(np.all(np.isfinite(v)))


# ------------------------------------------------------------------ tracker state
def _position(sysid: int, t_ms: int, pos: tuple[float, float, float], v1: bool = False) -> bytes:
    return _SOURCE.pack(ENC.local_position_ned_encode(t_ms, *pos, 0.0, 0.0, 0.0), sysid, v1=v1)


@st.composite
def _position_stream(draw: st.DrawFn) -> list[tuple[int, tuple[float, float, float]]]:
    """Positions with times that go forward, back a little (reordering) and carry NaN/inf."""
    out = []
    t = 50_000
    for _ in range(draw(st.integers(5, 40))):
        t = max(t + draw(st.integers(-3000, 500)), 0)
        pos = (draw(_floats), draw(st.floats(-100, 100)), draw(st.floats(-100, 100)))
        out.append((t, pos))
    return out


@settings(max_examples=60, deadline=None, database=None)
@given(_position_stream(), st.booleans())
def test_tracker_keeps_the_newest_finite_state(
    stream: list[tuple[int, tuple[float, float, float]]], v1: bool
) -> None:
    """After any stream the snapshot holds the newest-stamped finite position (reference model).

    The time rules alone: the reachability gate off (a bound no stream reaches) and a
    reboot believed at once (``confirm_samples`` 1); both have their own tests in
    tests/gcs/link/test_tracker.py."""
    codec = MavlinkCodec()
    tracker = VehicleTracker(TrackerConfig(plausible_acc_m_s2=1e30, confirm_samples=1))
    newest: tuple[int, tuple[float, float, float]] | None = None
    newest_i = 0
    for i, (t_ms, pos) in enumerate(stream):
        d = _decode_checked(codec, _position(1, t_ms, pos, v1), T0_UNIX + 0.01 * i)
        tracker.ingest_all(d.events)
        wire = tuple(float(np.float32(p)) for p in pos)
        if all(math.isfinite(p) for p in wire):
            assert len(d.events) == 1
            # newer replaces; back by <= reboot_jump_ms is a reordered packet (ignored)
            # unless it would have been on its way longer than max_reorder_s; back by more
            # is a reboot (replaces, the tracker's documented rule)
            in_flight_s = 0.01 * (i - newest_i) + 1e-3 * (newest[0] - t_ms) if newest else 0.0
            if (
                newest is None
                or t_ms > newest[0]
                or newest[0] - t_ms > REBOOT_JUMP_MS
                or in_flight_s > MAX_REORDER_S
            ):
                newest = (t_ms, wire)  # type: ignore[assignment]
                newest_i = i
        else:
            assert [r.reason for r in d.rejections] == ["invalid_value"]
    if newest is None:
        assert 1 not in tracker.sysids() or tracker.snapshot(1, T0_UNIX).pos_ned_m is None
        return
    snap = tracker.snapshot(1, T0_UNIX + 1.0)
    assert snap.state_time_boot_ms == newest[0]
    assert snap.pos_ned_m is not None
    np.testing.assert_array_equal(snap.pos_ned_m, newest[1])


@pytest.mark.parametrize(
    ("what", "frame", "reason"),
    [
        ("NaN north", _position(1, 2000, (math.nan, 0.0, -5.0)), "invalid_value"),
        ("inf down", _position(1, 2000, (0.0, 0.0, -math.inf)), "invalid_value"),
        ("sysid 0", _position(0, 2000, (9.0, 9.0, -9.0)), "sysid_zero"),
        ("our own sysid 255", _position(GCS_SYSID, 2000, (9.0, 9.0, -9.0)), "spoofed_own_sysid"),
        ("older (reordered)", _position(1, 500, (9.0, 9.0, -9.0)), None),
    ],
)
def test_absurd_packet_keeps_the_last_good_state(
    what: str, frame: bytes, reason: str | None
) -> None:
    codec = MavlinkCodec()
    tracker = VehicleTracker()
    tracker.ingest_all(
        _decode_checked(codec, _position(1, 1000, (1.0, 2.0, -10.0)), T0_UNIX).events
    )
    d = _decode_checked(codec, frame, T0_UNIX + 0.1)
    if reason is not None:
        assert [r.reason for r in d.rejections] == [reason], what
    tracker.ingest_all(d.events)
    snap = tracker.snapshot(1, T0_UNIX + 0.2)
    assert snap.pos_ned_m is not None and snap.pos_ned_m.tolist() == [1.0, 2.0, -10.0], what
    assert snap.state_time_boot_ms == 1000
    assert tracker.sysids() == [1]


def test_far_future_timestamp_does_not_replace_the_state() -> None:
    codec = MavlinkCodec()
    tracker = VehicleTracker()
    # shared clock: the vehicle's boot time 100 s is Unix T0 (no downlink delay)
    sync = _SOURCE.pack(ENC.system_time_encode(int(T0_UNIX * 1e6), 100_000), 1, v1=False)
    for data, rx in (
        (sync, T0_UNIX),
        (_position(1, 100_000, (1.0, 2.0, -10.0)), T0_UNIX),
        (_position(1, 0xFFFFFFFF, (9.0, 9.0, -9.0)), T0_UNIX + 0.1),
    ):
        tracker.ingest_all(_decode_checked(codec, data, rx).events)
    snap = tracker.snapshot(1, T0_UNIX + 0.2)
    assert snap.pos_ned_m is not None and snap.pos_ned_m.tolist() == [1.0, 2.0, -10.0]
    assert snap.state_age_s is not None and 0.0 <= snap.state_age_s < 1.0


# ------------------------------------------------------------------ signing on
SIGNED_REASONS = {"unsigned", "bad_signature", "replay", "stale_timestamp", "bad_crc"}


def test_signed_mode_mutation_3000_datagrams_are_all_accounted_for() -> None:
    """A codec with a key, fed right-key, wrong-key, unsigned, stale and replayed frames, mutated.

    Same invariant as without signing, and: every event comes from a frame signed
    with the key and never seen before (each such frame is one event at most).
    """
    from gcs.link import signing

    key, other = signing.key_from_passphrase("fuzz-key"), signing.key_from_passphrase("other")
    rng = np.random.default_rng(20261215)
    codec = MavlinkCodec(signing_key=key, signing_clock=lambda: T0_UNIX)
    tracker = VehicleTracker()
    plain = FrameSource()  # unsigned senders (sysids 1, 2, 3, 0, 255)

    def signer(k: bytes, sysid: int, now: float) -> mavlink2.MAVLink:
        mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        signing.configure_outgoing(mav, k, now_unix_s=now)
        return mav

    right = {s: signer(key, s, T0_UNIX) for s in (1, 2, 3, 0, GCS_SYSID)}
    wrong = {s: signer(other, s, T0_UNIX) for s in (1, 2, 3)}
    stale = {s: signer(key, s, T0_UNIX - 300.0) for s in (4, 5)}
    sent_signed: list[bytes] = []
    n_e = n_r = 0
    for i in range(3000):
        t_ms = 1000 + 10 * i
        frames = []
        for _ in range(int(rng.integers(1, 4))):
            r = rng.random()
            if r < 0.1 and sent_signed:  # replay an earlier right-key frame
                frames.append(sent_signed[int(rng.integers(len(sent_signed)))])
                continue
            raw = plain.frame(rng, t_ms)  # a random (maybe absurd) message, then re-packed
            if raw[0] == 0xFE:
                frames.append(mutate(rng, raw) if rng.random() < 0.3 else raw)  # MAVLink 1
                continue
            msg = mavlink2.MAVLink(None).parse_buffer(raw)
            assert msg is not None
            pool = right if r < 0.6 else wrong if r < 0.8 else stale if r < 0.85 else None
            if pool is None:
                frames.append(raw)
                continue
            mav = pool[list(pool)[int(rng.integers(len(pool)))]]
            f = bytes(msg[0].pack(mav))
            mav.seq = (mav.seq + 1) % 256
            if pool is right:
                sent_signed.append(f)
            frames.append(mutate(rng, f) if rng.random() < 0.3 else f)
        data = b"".join(frames)
        d = _decode_checked(codec, data, T0_UNIX + 0.01 * i)
        tracker.ingest_all(d.events)
        n_e += len(d.events)
        n_r += len(d.rejections)
    stats = codec.peer_stats(PEER)
    assert stats.datagrams == 3000
    assert stats.frames_ok == n_e and stats.rejected_total == n_r
    assert n_e <= len(sent_signed)
    assert set(stats.rejected) >= SIGNED_REASONS, stats.rejected
    assert n_e > 500
    assert not {0, GCS_SYSID, 4, 5} & set(tracker.sysids())
