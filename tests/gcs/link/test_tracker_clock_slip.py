"""A vehicle boot clock that slips against ours (a SITL starved of CPU pauses its physics
and its clock with it).

With a shared clock (a Unix time that agrees with ours within the round trip)
SYSTEM_TIME gives the boot offset exactly, so the tracker
follows a slip from the next SYSTEM_TIME on (no median window to wait out):
measurement times, hence ages, stay right. With TIMESYNC only (ArduPilot SITL: its Unix
time is its GPS clock), the second reply beyond the window's offset interval moves the
mapping (module notes (b) 2 of :mod:`gcs.link.tracker`); a steady clock on a jittery link
never does, nor does one reply held up on our side.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from gcs.link.codec import MavlinkCodec
from gcs.link.tracker import VehicleTracker
from tests.helpers.link import T0, Feed


@pytest.mark.parametrize("slip_s", [0.05, 0.45, 0.9])
def test_boot_offset_follows_a_slip_at_the_next_system_time(slip_s: float) -> None:
    tracker = VehicleTracker()
    f = Feed(tracker)
    boot_unix = T0 - 100.0
    _, ts1 = MavlinkCodec().timesync_request(T0 - 1)  # a round trip of 200 ms
    tracker.timesync_sent(ts1)
    f.timesync(T0 - 0.8, tc1=round((T0 - 0.9) * 1e9), ts1=ts1)  # tc1 a Unix time
    for k in range(10):  # 2 Hz, steady
        sent = T0 + 0.5 * k
        f.system_time(
            sent + 0.1, unix_usec=round(sent * 1e6), boot_ms=round((sent - boot_unix) * 1e3)
        )
    # the vehicle's physics paused for slip_s: its boot clock is now behind by that much
    sent = T0 + 5.5  # no SYSTEM_TIME during the pause; the boot clock never goes back
    f.system_time(
        sent + 0.1, unix_usec=round(sent * 1e6), boot_ms=round((sent - slip_s - boot_unix) * 1e3)
    )
    measured_at = sent + 0.2
    f.position(measured_at + 0.1, boot_ms=round((measured_at - slip_s - boot_unix) * 1e3))
    snap = tracker.snapshot(1, measured_at + 0.3)
    assert snap.boot_offset_s == pytest.approx(boot_unix + slip_s, abs=1e-3)
    assert snap.state_time_s == pytest.approx(measured_at, abs=1e-3)
    assert snap.state_age_s == pytest.approx(0.3, abs=1e-3)


BOOT_UNIX_S = T0 - 100.0  # the vehicle booted 100 s before our fake clock starts


class Vehicle:
    """A vehicle clock ``boot(t) = t - BOOT_UNIX_S - lag(t)`` answering TIMESYNC over a link
    of the given one-way delays."""

    def __init__(self, tracker: VehicleTracker, lag_s: Callable[[float], float]) -> None:
        self.tracker, self.lag_s, self.f = tracker, lag_s, Feed(tracker)
        self.codec = MavlinkCodec()

    def boot_s(self, t: float) -> float:
        return t - BOOT_UNIX_S - self.lag_s(t)

    def reply(self, t_send: float, up_s: float, down_s: float, held_s: float = 0.0) -> None:
        """A TIMESYNC request sent at ``t_send``, read by the vehicle ``up_s`` later, its
        reply received ``down_s`` after that and handed to the tracker ``held_s`` later."""
        _, ts1 = self.codec.timesync_request(t_send)
        self.tracker.timesync_sent(ts1)
        t_read = t_send + up_s
        rx = t_read + down_s + held_s
        self.f.timesync(rx, tc1=round(self.boot_s(t_read) * 1e9), ts1=ts1)

    def position(self, t_meas: float, down_s: float) -> None:
        self.f.position(t_meas + down_s, boot_ms=round(self.boot_s(t_meas) * 1e3))


def _offset_error_s(tracker: VehicleTracker, v: Vehicle, now: float) -> float:
    """The mapping's error at ``now``: what it says the vehicle's clock reads, minus the truth."""
    snap = tracker.snapshot(1, now)
    assert snap.boot_offset_s is not None
    return (snap.boot_offset_s + v.boot_s(now)) - now


def test_a_steady_clock_on_a_jittery_link_never_slips() -> None:
    """Delays at or above the floors with 40 ms of jitter, 200 replies: no slip, and the
    mapping never puts a measurement later than it was taken."""
    rng = np.random.default_rng(7)
    tracker = VehicleTracker()
    tracker.set_delay_floors(0.15, 0.3)
    v = Vehicle(tracker, lambda t: 0.0)
    for k in range(200):
        t = T0 + k
        v.reply(t, 0.15 + rng.uniform(0, 0.04), 0.3 + rng.uniform(0, 0.04))
        err = _offset_error_s(tracker, v, t + 0.9)
        assert -0.04 - 1e-6 <= err <= 1e-6  # never ahead; within the jitter
    assert tracker.snapshot(1, T0 + 200).counters.clock_slips == 0


def test_one_reply_held_up_on_our_side_is_not_a_slip() -> None:
    """Floors above the round trip (the offset then rests on each reply's receive time): a
    reply read 0.3 s late by a starved GCS does not move the mapping."""
    tracker = VehicleTracker()
    tracker.set_delay_floors(0.1, 0.1)  # a loopback of 2 ms: floors above the round trip
    v = Vehicle(tracker, lambda t: 0.0)
    for k in range(10):
        v.reply(T0 + k, 0.001, 0.001, held_s=0.3 if k == 6 else 0.0)
    snap = tracker.snapshot(1, T0 + 10)
    assert snap.counters.clock_slips == 0
    assert abs(_offset_error_s(tracker, v, T0 + 10)) <= 0.002


@pytest.mark.parametrize("slip_s", [0.03, 0.17, 0.5, -0.2])
def test_the_mapping_follows_a_slip_at_the_second_reply(slip_s: float) -> None:
    """The vehicle clock falls behind by ``slip_s`` (its physics paused; negative: stepped
    ahead) between two replies of a steady 1 Hz stream over 150/300 ms: the first reply
    after it is held back (``clock_suspect``), the second moves the mapping; ages and the
    downlink measured after it are right again, and what was measured before is dropped."""
    tracker = VehicleTracker()
    tracker.set_delay_floors(0.15, 0.3)
    t_slip = T0 + 10.5
    v = Vehicle(tracker, lambda t: slip_s if t >= t_slip else 0.0)
    for k in range(11):
        v.reply(T0 + k, 0.151, 0.302)
        v.position(T0 + k + 0.2, 0.302)
    assert tracker.snapshot(1, T0 + 11).downlink_delay_s == pytest.approx(0.302, abs=1e-3)
    v.reply(T0 + 11, 0.151, 0.302)
    assert tracker.clock_suspect(1)
    assert tracker.snapshot(1, T0 + 11.5).counters.clock_slips == 0
    v.reply(T0 + 11.5, 0.151, 0.302)  # asked again at once
    assert not tracker.clock_suspect(1)
    snap = tracker.snapshot(1, T0 + 12)
    assert snap.counters.clock_slips == 1
    assert snap.downlink_delay_s is None  # measured with the old mapping: dropped
    assert -0.002 <= _offset_error_s(tracker, v, T0 + 12) <= 1e-6
    v.position(T0 + 12.2, 0.302)
    snap = tracker.snapshot(1, T0 + 12.6)
    assert snap.downlink_delay_s == pytest.approx(0.302, abs=2e-3)
    assert snap.state_age_s == pytest.approx(0.4, abs=2e-3)


def test_a_reply_beyond_the_window_that_the_next_refutes_is_dropped() -> None:
    """A suspicious reply (a forged tc1 echoing our request) followed by a genuine one: no
    slip, the mapping stays, the suspicious reply never enters the window."""
    tracker = VehicleTracker()
    tracker.set_delay_floors(0.15, 0.3)
    v = Vehicle(tracker, lambda t: 0.0)
    for k in range(5):
        v.reply(T0 + k, 0.151, 0.302)
    _, ts1 = v.codec.timesync_request(T0 + 5)
    tracker.timesync_sent(ts1)
    v.f.timesync(T0 + 5.46, tc1=round((v.boot_s(T0 + 5.15) + 0.4) * 1e9), ts1=ts1)
    assert tracker.clock_suspect(1)
    v.reply(T0 + 6, 0.151, 0.302)
    assert not tracker.clock_suspect(1)
    assert tracker.snapshot(1, T0 + 7).counters.clock_slips == 0
    assert -0.002 <= _offset_error_s(tracker, v, T0 + 7) <= 1e-6
