"""Tests of gcs/link/tracker.py with a fake clock: modes, loss, delays, ages, staleness."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.codec import MavlinkCodec
from gcs.link.events import LocalPositionNed
from gcs.link.tracker import TrackerConfig, VehicleTracker
from tests.helpers.link import (
    APM,
    CAMERA,
    GCS_TYPE,
    INVALID,
    PX4,
    T0,
    Feed,
    heartbeat_event,
    pack_next,
)


@pytest.fixture
def tracker() -> VehicleTracker:
    return VehicleTracker()


@pytest.mark.parametrize(
    ("autopilot", "custom", "name"),
    [
        (PX4, 6 << 16, "OFFBOARD"),
        (PX4, (4 << 16) | (3 << 24), "AUTO.LOITER"),
        (PX4, 3 << 16, "POSCTL"),
        (APM, 4, "GUIDED"),
        (APM, 5, "LOITER"),
        (APM, 9, "LAND"),
        (APM, 17, "BRAKE"),
        (APM, 0, "STABILIZE"),
        (APM, 3, "AUTO"),
        (APM, 6, "RTL"),
    ],
)
def test_mode_decoding_both_firmwares(
    tracker: VehicleTracker, autopilot: int, custom: int, name: str
) -> None:
    Feed(tracker).heartbeat(T0, autopilot=autopilot, custom=custom)
    snap = tracker.snapshot(1, T0)
    assert (snap.mode_name, snap.autopilot, snap.custom_mode) == (name, autopilot, custom)


def test_armed_flag_follows_heartbeats_once_repeated(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    f.heartbeat(T0, base=1 | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
    assert tracker.snapshot(1, T0).armed
    f.heartbeat(T0 + 1, base=1)
    snap = tracker.snapshot(1, T0 + 1)
    assert snap.armed, "a change is believed only when the next heartbeat repeats it"
    assert snap.last_heartbeat_rx_s == T0 + 1 and snap.mode_rx_s == T0  # alive, mode older
    f.heartbeat(T0 + 2, base=1)
    snap = tracker.snapshot(1, T0 + 2)
    assert not snap.armed and snap.mode_rx_s == T0 + 2


def test_one_forged_heartbeat_between_genuine_ones_changes_nothing(
    tracker: VehicleTracker,
) -> None:
    """A forged AUTO.LAND (ArduPilot LAND, custom mode 9) heartbeat between GUIDED ones
    (mode 4) is never believed, however often it comes, while the genuine ones keep coming
    between them; it is counted each time it is not repeated."""
    f = Feed(tracker)
    armed = 1 | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    for i in range(5):
        f.heartbeat(T0 + i, autopilot=APM, custom=4, base=armed)
        f.heartbeat(T0 + i + 0.5, autopilot=APM, custom=9, base=armed)
        snap = tracker.snapshot(1, T0 + i + 0.5)
        assert (snap.mode_name, snap.armed) == ("GUIDED", True)
    f.heartbeat(T0 + 5, autopilot=APM, custom=4, base=armed)
    assert tracker.snapshot(1, T0 + 5).counters.unconfirmed_modes == 5
    # the vehicle itself changes: believed at the repeat
    f.heartbeat(T0 + 6, autopilot=APM, custom=9, base=armed)
    f.heartbeat(T0 + 7, autopilot=APM, custom=9, base=armed)
    assert tracker.snapshot(1, T0 + 7).mode_name == "LAND"


def test_off_route_heartbeats_are_counted(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    f.heartbeat(T0, autopilot=APM, custom=4)
    tracker.off_route(heartbeat_event(f._hdr(T0 + 0.5, None, None), autopilot=APM, custom=9))
    snap = tracker.snapshot(1, T0 + 0.5)
    assert snap.counters.off_route == 1 and snap.mode_name == "GUIDED"


def test_camera_and_other_gcs_heartbeats_do_not_count(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    f.heartbeat(T0, autopilot=APM, custom=4)
    f.heartbeat(T0 + 0.5, autopilot=INVALID, mav_type=CAMERA, custom=0, compid=100)
    snap = tracker.snapshot(1, T0 + 0.5)
    assert snap.mode_name == "GUIDED" and snap.last_heartbeat_rx_s == T0
    Feed(tracker, sysid=254).heartbeat(T0, autopilot=INVALID, mav_type=GCS_TYPE)
    assert tracker.sysids() == [1] and dict(tracker.other_gcs()) == {254: T0}


@pytest.mark.parametrize(
    ("seqs", "lost", "reordered", "duplicates"),
    [
        ([0, 1, 2, 3, 4], 0, 0, 0),
        ([0, 1, 2, 5, 6, 7], 2, 0, 0),
        ([250, 251, 252, 253, 254, 255, 0, 1, 2], 0, 0, 0),  # wrap-around is not loss
        ([254, 255, 3], 3, 0, 0),  # loss across the wrap
        ([0, 1, 3, 2, 4], 0, 1, 0),  # late frame: not lost after all
        ([0, 1, 1, 2], 0, 0, 1),
        ([10, 20, 30], 18, 0, 0),
    ],
)
def test_sequence_gap_loss(
    tracker: VehicleTracker, seqs: list[int], lost: int, reordered: int, duplicates: int
) -> None:
    f = Feed(tracker)
    for i, s in enumerate(seqs):
        f.position(T0 + i * 0.02, boot_ms=1000 + i, seq=s)
    c = tracker.snapshot(1, T0 + 1).counters
    assert (c.lost, c.reordered, c.duplicates, c.received) == (
        lost,
        reordered,
        duplicates,
        len(seqs),
    )
    assert c.loss_ratio == pytest.approx(lost / (lost + len(seqs)))


def test_loss_is_counted_per_component(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    f.heartbeat(T0, seq=0, compid=1)
    f.heartbeat(T0, seq=100, autopilot=INVALID, compid=100)
    f.heartbeat(T0 + 1, seq=1, compid=1)
    f.heartbeat(T0 + 1, seq=101, autopilot=INVALID, compid=100)
    assert tracker.snapshot(1, T0 + 1).counters.lost == 0


def test_timesync_round_trip_from_a_fake_clock(tracker: VehicleTracker) -> None:
    codec = MavlinkCodec()
    f = Feed(tracker)
    rtts = [0.050, 0.052, 0.048, 0.900, 0.051]  # one late reply: the median ignores it
    for i, rtt in enumerate(rtts):
        t_send = T0 + i
        _, ts1 = codec.timesync_request(t_send)
        tracker.timesync_sent(ts1)
        f.timesync(t_send + rtt, tc1=int((10 + i) * 1e9), ts1=ts1)
    snap = tracker.snapshot(1, T0 + 10)
    assert snap.rtt_s == pytest.approx(0.051, abs=1e-6)
    assert snap.rtt_last_s == pytest.approx(0.051, abs=1e-6)
    # a reply to a request we did not send (another GCS's) and a duplicate reply are not samples
    f.timesync(T0 + 20, tc1=5, ts1=12345)
    f.timesync(T0 + 21, tc1=5, ts1=ts1)
    assert tracker.snapshot(1, T0 + 21).counters.timesync_unmatched == 2
    assert tracker.snapshot(1, T0 + 21).rtt_s == pytest.approx(0.051, abs=1e-6)


def _round_trip(tracker: VehicleTracker, f: Feed, t_send: float, rtt: float, tc1_ns: int) -> None:
    """One TIMESYNC exchange of ours: sent at ``t_send``, answered with ``tc1_ns``."""
    _, ts1 = MavlinkCodec().timesync_request(t_send)
    tracker.timesync_sent(ts1)
    f.timesync(t_send + rtt, tc1=tc1_ns, ts1=ts1)


def test_downlink_delay_boot_offset_and_age_from_a_unix_time_that_agrees(
    tracker: VehicleTracker,
) -> None:
    f = Feed(tracker)
    boot_unix = T0 - 100.0  # the vehicle booted 100 s before T0, on our clock
    delay = 0.080
    # a round trip of 160 ms; tc1 a Unix time (not a boot clock: no offset sample)
    _round_trip(tracker, f, T0 - 1.0, 2 * delay, round((T0 - 1.0) * 1e9))
    for k in range(5):
        sent = T0 + k * 1.0
        f.system_time(
            sent + delay, unix_usec=round(sent * 1e6), boot_ms=round((sent - boot_unix) * 1e3)
        )
    measured_at = T0 + 4.5  # the measurement was taken at this instant (vehicle clock)
    f.position(measured_at + delay, boot_ms=round((measured_at - boot_unix) * 1e3))
    now = T0 + 4.7
    snap = tracker.snapshot(1, now)
    assert snap.downlink_delay_s == pytest.approx(delay, abs=1e-5)
    assert snap.boot_offset_s == pytest.approx(boot_unix, abs=1e-5)
    assert snap.boot_offset_source == "system_time"
    assert snap.state_time_s == pytest.approx(measured_at, abs=1e-5)
    assert snap.state_age_s == pytest.approx(now - measured_at, abs=1e-5)
    assert snap.state_rx_time_s == pytest.approx(measured_at + delay)
    assert tracker.to_our_clock(1, 1000) == pytest.approx(boot_unix + 1.0, abs=1e-5)
    assert snap.counters.unix_disagree == 0


@pytest.mark.parametrize("unix_error_s", [-1.43, -0.5, 0.3])
def test_a_unix_time_that_disagrees_with_ours_is_never_used(unix_error_s: float) -> None:
    """ArduPilot SITL's Unix time is its simulated GPS clock (1.43 s behind ours, measured):
    a one-way delay outside [0, rtt] is not ours; TIMESYNC maps the clock instead."""
    tracker = VehicleTracker()
    f = Feed(tracker)
    boot_unix = T0 - 40.0
    up, down = 0.002, 0.002
    _round_trip(tracker, f, T0, up + down, round((T0 + up - boot_unix) * 1e9))
    for k in range(3):
        sent = T0 + 0.5 + k
        f.system_time(
            sent + down,
            unix_usec=round((sent + unix_error_s) * 1e6),
            boot_ms=round((sent - boot_unix) * 1e3),
        )
    snap = tracker.snapshot(1, T0 + 4)
    assert snap.boot_offset_source == "timesync"
    assert snap.counters.unix_disagree == 3
    # the earliest the vehicle can have read its clock: ages never too small, off by <= rtt
    assert boot_unix - (up + down) <= snap.boot_offset_s <= boot_unix


def test_a_unix_time_that_keeps_disagreeing_voids_the_mapping_it_gave() -> None:
    tracker = VehicleTracker()
    f = Feed(tracker)
    boot_unix = T0 - 40.0
    _round_trip(tracker, f, T0, 0.1, round((T0 + 0.05 - boot_unix) * 1e9))
    sent = T0 + 1.0
    f.system_time(sent + 0.05, unix_usec=round(sent * 1e6), boot_ms=round((sent - boot_unix) * 1e3))
    assert tracker.snapshot(1, T0 + 2).boot_offset_source == "system_time"
    for k in range(3):  # the vehicle's Unix clock jumped 2 s ahead (a GPS fix, a spoofer)
        assert tracker.snapshot(1, T0 + 2 + k).boot_offset_source == "system_time"
        sent = T0 + 2.0 + k
        f.system_time(
            sent + 0.05, unix_usec=round((sent + 2) * 1e6), boot_ms=round((sent - boot_unix) * 1e3)
        )
    snap = tracker.snapshot(1, T0 + 5)
    assert snap.boot_offset_source == "timesync" and snap.counters.unix_disagree == 3


@pytest.mark.parametrize(("up", "down"), [(0.150, 0.300), (0.0, 0.2), (0.3, 0.0)])
def test_without_a_shared_clock_the_floors_split_the_round_trip(up: float, down: float) -> None:
    """One-way delays are not observable from a round trip alone: with the link's configured
    floors the mapping is exact; without them every age is at least the true one."""
    boot_unix = T0 - 50.0

    def offset_and_downlink(floors: tuple[float, float] | None) -> tuple[float, float]:
        tracker = VehicleTracker(TrackerConfig(shared_clock=False))
        if floors is not None:
            tracker.set_delay_floors(*floors)
        f = Feed(tracker)
        for k in range(3):  # the vehicle reads its clock when our request arrives
            t = T0 + k
            _round_trip(tracker, f, t, up + down, round((t + up - boot_unix) * 1e9))
        measured_at = T0 + 3.5
        f.position(measured_at + down, boot_ms=round((measured_at - boot_unix) * 1e3))
        snap = tracker.snapshot(1, T0 + 4)
        assert snap.boot_offset_source == "timesync" and snap.downlink_delay_s is not None
        assert snap.boot_offset_s is not None
        return snap.boot_offset_s, snap.downlink_delay_s

    exact_offset, exact_down = offset_and_downlink((up, down))
    assert exact_offset == pytest.approx(boot_unix, abs=1e-6)
    assert exact_down == pytest.approx(down, abs=1e-6)
    blind_offset, blind_down = offset_and_downlink(None)
    assert blind_offset == pytest.approx(boot_unix - up, abs=1e-6)  # measurements look older
    assert blind_down == pytest.approx(down + up, abs=1e-6)  # the whole round trip


def test_without_a_round_trip_system_time_maps_the_clock_by_the_downlink_floor() -> None:
    tracker = VehicleTracker(TrackerConfig(shared_clock=False))
    tracker.set_delay_floors(0.05, 0.1)
    f = Feed(tracker)
    boot_unix = T0 - 50.0
    f.system_time(T0 + 1.0 + 0.1, unix_usec=0, boot_ms=round((T0 + 1.0 - boot_unix) * 1e3))
    snap = tracker.snapshot(1, T0 + 2)
    assert snap.boot_offset_source == "receive_time"
    assert snap.boot_offset_s == pytest.approx(boot_unix, abs=1e-4)


def test_age_unknown_without_clock_offset(tracker: VehicleTracker) -> None:
    Feed(tracker).position(T0, boot_ms=5000)
    snap = tracker.snapshot(1, T0 + 1)
    assert snap.pos_ned_m is not None and snap.state_age_s is None and snap.state_time_s is None


def test_reordered_older_position_is_ignored(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    f.position(T0 + 0.10, boot_ms=2000, pos=(2.0, 0.0, 0.0))
    f.position(T0 + 0.11, boot_ms=1900, pos=(1.9, 0.0, 0.0))  # sent earlier, arrived later
    f.position(T0 + 0.12, boot_ms=2000, pos=(9.9, 0.0, 0.0))  # same vehicle time: a duplicate
    snap = tracker.snapshot(1, T0 + 0.2)
    np.testing.assert_array_equal(snap.pos_ned_m, [2.0, 0.0, 0.0])
    assert snap.state_time_boot_ms == 2000 and snap.counters.ignored_old == 2
    f.position(T0 + 0.13, boot_ms=2100, pos=(2.1, 0.0, 0.0))
    np.testing.assert_array_equal(tracker.snapshot(1, T0 + 0.2).pos_ned_m, [2.1, 0.0, 0.0])


def test_reboot_resets_instead_of_freezing(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    f.system_time(T0, unix_usec=round(T0 * 1e6), boot_ms=600_000)
    f.position(T0, boot_ms=600_000, pos=(5.0, 0.0, 0.0))
    n = tracker.config.confirm_samples
    for i in range(n):  # clock went back 10 min: a reboot, once a run of the new clock came
        assert tracker.snapshot(1, T0 + 20).counters.reboots == 0
        f.position(T0 + 20 + 0.02 * i, boot_ms=1_000 + 20 * i, pos=(0.0, 0.0, 0.0))
    snap = tracker.snapshot(1, T0 + 21)
    np.testing.assert_array_equal(snap.pos_ned_m, [0.0, 0.0, 0.0])
    assert snap.counters.reboots == 1 and snap.boot_offset_s is None
    assert snap.counters.unconfirmed_reboots == n - 1


def test_a_restart_after_a_few_seconds_of_uptime_is_a_reboot(tracker: VehicleTracker) -> None:
    """A clock back by less than reboot_jump_ms is still a reboot when no reordering explains
    it: stamped 3 s before the newest frame and received 1 s after it, it would have been on
    its way 4 s longer (max_reorder_s 2). A frame 1.5 s older received 0.2 s later could be a
    reordered one: ignored."""
    f = Feed(tracker)
    f.position(T0, boot_ms=3_000, pos=(5.0, 0.0, 0.0))
    f.position(T0 + 0.2, boot_ms=1_500, pos=(4.0, 0.0, 0.0))
    snap = tracker.snapshot(1, T0 + 0.3)
    assert snap.state_time_boot_ms == 3_000 and snap.counters.ignored_old == 1
    n = tracker.config.confirm_samples
    for i in range(n):  # restarted, heard again 1 s after its last frame
        assert tracker.snapshot(1, T0 + 1).counters.reboots == 0
        f.position(T0 + 1 + 0.02 * i, boot_ms=10 + 20 * i, pos=(0.0, 0.0, 0.0))
    snap = tracker.snapshot(1, T0 + 2)
    assert snap.counters.reboots == 1
    assert snap.state_time_boot_ms == 10 + 20 * (n - 1)


@pytest.mark.parametrize(
    ("stale_after_s", "dt", "stale"), [(3.0, 2.9, False), (3.0, 3.1, True), (1.0, 1.5, True)]
)
def test_stale_marking_with_a_fake_clock(stale_after_s: float, dt: float, stale: bool) -> None:
    tracker = VehicleTracker(TrackerConfig(stale_after_s=stale_after_s))
    f = Feed(tracker)
    f.heartbeat(T0)
    f.position(T0 + dt, boot_ms=1000)  # telemetry without heartbeats does not keep it alive
    assert tracker.snapshot(1, T0 + dt).stale is stale


def test_vehicle_without_heartbeat_is_stale(tracker: VehicleTracker) -> None:
    Feed(tracker).position(T0, boot_ms=1)
    assert tracker.snapshot(1, T0).stale


def test_uplink_delay_from_echoed_setpoint(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    boot_unix = T0 - 10.0
    f.system_time(T0, unix_usec=round(T0 * 1e6), boot_ms=10_000)  # offset = boot_unix

    def boot_ms(t: float) -> int:
        return round((t - boot_unix) * 1e3)

    a, b = (1.0, 2.0, -3.0), (1.5, 2.0, -3.0)
    for k in range(5):  # constant setpoint streamed at 20 Hz: one marker only
        tracker.setpoint_sent(1, send_time_s=T0 + 1.0 + 0.05 * k, pos_ned_m=a)
    f.target(T0 + 1.4, boot_ms(T0 + 1.3), a)  # applied and echoed 0.3 s after the first send
    f.target(T0 + 1.5, boot_ms(T0 + 1.4), a)  # later echoes of the same values: no new sample
    tracker.setpoint_sent(1, send_time_s=T0 + 2.0, pos_ned_m=b)
    f.target(T0 + 2.1, boot_ms(T0 + 2.0), a)  # not applied yet
    f.target(T0 + 2.3, boot_ms(T0 + 2.2), b)
    snap = tracker.snapshot(1, T0 + 3)
    assert snap.counters.uplink_samples == 2
    assert snap.uplink_delay_s == pytest.approx((0.3 + 0.2) / 2, abs=1e-3)


def test_message_rates(tracker: VehicleTracker) -> None:
    f = Feed(tracker)
    for k in range(150):  # 50 Hz for 3 s
        f.position(T0 + k * 0.02, boot_ms=k * 20)
    for k in range(3):
        f.heartbeat(T0 + k)
    rates = tracker.snapshot(1, T0 + 2.99).rates_hz
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(50.0, rel=0.05)
    assert rates["HEARTBEAT"] == pytest.approx(1.0, rel=0.05)
    # a stream that stopped decays instead of showing its old rate forever
    assert tracker.snapshot(1, T0 + 30).rates_hz["LOCAL_POSITION_NED"] < 5.0


def test_snapshot_is_immutable(tracker: VehicleTracker) -> None:
    Feed(tracker).position(T0, boot_ms=1)
    snap = tracker.snapshot(1, T0)
    assert snap.pos_ned_m is not None
    with pytest.raises(ValueError):
        snap.pos_ned_m[0] = 5.0
    with pytest.raises(AttributeError):
        snap.stale = False  # type: ignore[misc]
    with pytest.raises(KeyError):
        tracker.snapshot(99, T0)


def test_acks_params_and_statustext_are_kept(tracker: VehicleTracker) -> None:
    # as the codec decodes them: an ACK to a GCS (255, 190), a REAL32 parameter (first of 10)
    vehicle = mavlink2.MAVLink(None, 1, 1)
    replies = [
        vehicle.command_ack_encode(400, 0, 0, 0, 255, 190),
        vehicle.param_value_encode(b"SIM_LAT_UP_MS", 150.0, 9, 10, 0),
    ]
    data = b"".join(pack_next(vehicle, m) for m in replies)
    for event in MavlinkCodec().decode_datagram(data, rx_time_s=T0, peer="vehicle").events:
        tracker.ingest(event)
    ack = tracker.last_ack(1, 400)
    assert ack is not None and ack.result == 0
    p = tracker.param(1, "SIM_LAT_UP_MS")
    assert p is not None and p.param_value == 150.0
    assert tracker.last_ack(1, 22) is None and tracker.param(2, "X") is None


def test_ack_to_another_ground_station_is_not_ours(tracker: VehicleTracker) -> None:
    """Only ACKs addressed to us (or to nobody: target 0) answer our commands."""
    vehicle = mavlink2.MAVLink(None, 1, 1)
    ours, other = (255, 190), (255, 191)

    def ack(target: tuple[int, int], result: int, t: float) -> None:
        data = pack_next(vehicle, vehicle.command_ack_encode(400, result, 0, 0, *target))
        for event in MavlinkCodec().decode_datagram(data, rx_time_s=t, peer="v").events:
            tracker.ingest(event)

    ack(ours, 0, T0)
    ack(other, 4, T0 + 1.0)
    got = tracker.last_ack(1, 400, to=ours)
    assert got is not None and got.result == 0 and got.rx_time_s == T0
    assert tracker.last_ack(1, 400) is not None and tracker.last_ack(1, 400).result == 4
    ack((0, 0), 2, T0 + 2.0)  # a sender that does not fill the target
    got = tracker.last_ack(1, 400, to=ours)
    assert got is not None and got.result == 2
    assert tracker.last_ack(1, 400, to=(250, 1)) is not None  # unaddressed: anyone's
    ack(other, 4, T0 + 3.0)
    assert tracker.last_ack(1, 400, to=(250, 1)).result == 2  # type: ignore[union-attr]


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="stale_after_s"):
        TrackerConfig(stale_after_s=0.0)
    with pytest.raises(ValueError):
        TrackerConfig(window=0)


def test_a_report_the_vehicle_cannot_have_reached_is_rejected(tracker: VehicleTracker) -> None:
    """A forged LOCAL_POSITION_NED 10 m off the track, stamped ahead of the genuine stream:
    rejected (not reachable in 20 ms at any plausible acceleration), counted, flagged; the
    genuine stream goes on (the forged stamp did not advance the track's time)."""
    f = Feed(tracker)
    for k in range(5):
        f.position(T0 + 0.02 * k, boot_ms=1_000 + 20 * k, pos=(0.0, 0.0, -10.0))
    f.position(T0 + 0.085, boot_ms=1_380, pos=(10.0, 0.0, -10.0))  # forged, 300 ms ahead
    snap = tracker.snapshot(1, T0 + 0.09)
    np.testing.assert_array_equal(snap.pos_ned_m, [0.0, 0.0, -10.0])
    assert snap.counters.implausible == 1 and snap.spoof_suspected
    f.position(T0 + 0.10, boot_ms=1_100, pos=(0.0, 0.0, -10.0))  # genuine: accepted
    assert tracker.snapshot(1, T0 + 0.1).state_time_boot_ms == 1_100
    assert not tracker.snapshot(1, T0 + 0.1 + 5.1).spoof_suspected  # the flag times out


def test_a_forged_track_interleaved_with_the_genuine_one_never_takes_over(
    tracker: VehicleTracker,
) -> None:
    """A spoofer's own self-consistent stream 10 m off: as long as the genuine stream goes
    on between its reports, none is accepted however many it sends."""
    f = Feed(tracker)
    for k in range(40):
        f.position(T0 + 0.02 * k, boot_ms=1_000 + 20 * k, pos=(0.0, 0.0, -10.0))
        f.position(T0 + 0.02 * k + 0.01, boot_ms=1_010 + 20 * k, pos=(10.0, 0.0, -10.0))
    snap = tracker.snapshot(1, T0 + 1.0)
    np.testing.assert_array_equal(snap.pos_ned_m, [0.0, 0.0, -10.0])
    assert snap.counters.implausible == 40 and snap.counters.track_resets == 0


def test_a_jump_that_stays_is_a_new_track(tracker: VehicleTracker) -> None:
    """An EKF reset: the reports jump and stay consistent with each other, nothing of the
    old track comes any more; after ``confirm_samples`` of them they are the track."""
    f = Feed(tracker)
    f.position(T0, boot_ms=1_000, pos=(0.0, 0.0, -10.0))
    n = tracker.config.confirm_samples
    for k in range(1, n + 1):
        f.position(T0 + 0.02 * k, boot_ms=1_000 + 20 * k, pos=(5.0, 0.0, -10.0))
        expected = [5.0, 0.0, -10.0] if k == n else [0.0, 0.0, -10.0]
        np.testing.assert_array_equal(tracker.snapshot(1, T0 + 0.2).pos_ned_m, expected)
    snap = tracker.snapshot(1, T0 + 0.2)
    assert snap.counters.track_resets == 1 and snap.counters.implausible == n


@pytest.mark.parametrize("acc_m_s2", [5.0, 15.0])
def test_a_hard_but_possible_manoeuvre_passes_the_gate(acc_m_s2: float) -> None:
    """Reports of a vehicle accelerating at up to the gate's bound are all accepted."""
    tracker = VehicleTracker()
    dt = 0.02
    for k in range(50):
        t = k * dt
        x, v = 0.5 * acc_m_s2 * t * t, acc_m_s2 * t
        tracker.ingest(
            LocalPositionNed(
                sysid=1,
                compid=1,
                seq=k % 256,
                rx_time_s=T0 + t,
                time_boot_ms=1_000 + round(1e3 * t),
                pos_ned_m=(x, 0.0, -10.0),
                vel_ned_m_s=(v, 0.0, 0.0),
            )
        )
    assert tracker.snapshot(1, T0 + 1.0).counters.implausible == 0
