"""Tests of gcs/link/tracker.py's causality rule (module notes (d)): a vehicle clock may run
ahead of the genuine stream by no more than the measured link delay and the offset's own
error, and a clock that really moved ahead is re-accepted only after a run of its own."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.link.codec import MavlinkCodec
from gcs.link.tracker import VehicleTracker
from tests.helpers.link import T0, Feed

BOOT_UNIX = T0 - 100.0
"""The vehicle booted 100 s before T0, on our clock."""


def _boot_ms(t_measured: float) -> int:
    return round((t_measured - BOOT_UNIX) * 1e3)


def _timesync_mapped(rtt_s: float, uplink_floor_s: float = 0.0) -> tuple[VehicleTracker, Feed]:
    """A tracker whose clock mapping comes from TIMESYNC (no shared clock): three round trips
    of ``rtt_s``, the vehicle reading ``tc1`` half-way."""
    tracker = VehicleTracker()
    tracker.set_delay_floors(uplink_floor_s, 0.0)
    f = Feed(tracker)
    codec = MavlinkCodec()
    for k in range(3):
        t_send = T0 - 3.0 + k
        _, ts1 = codec.timesync_request(t_send)
        tracker.timesync_sent(ts1)
        tc1_ns = round((t_send + rtt_s / 2 - BOOT_UNIX) * 1e9)
        f.timesync(t_send + rtt_s, tc1=tc1_ns, ts1=ts1)
    assert tracker.snapshot(1, T0).boot_offset_source == "timesync"
    return tracker, f


def test_a_forged_stamp_ahead_of_a_fast_link_is_rejected_at_the_same_position() -> None:
    """The attack the reachability gate cannot see: a forged report at the genuine position,
    stamped 300 ms ahead of the genuine 5 ms-delay stream. It claims to have been measured
    after it arrived: rejected, counted, flagged; the genuine stream is never taken for old."""
    tracker, f = _timesync_mapped(rtt_s=0.004)
    delay = 0.005
    for k in range(20):
        t = T0 + 0.05 * k
        f.position(t + delay, boot_ms=_boot_ms(t), pos=(0.0, 0.0, -10.0))
        forged_rx = t + delay + 0.01
        f.position(forged_rx, boot_ms=_boot_ms(forged_rx + 0.3), pos=(0.0, 0.0, -10.0))
    snap = tracker.snapshot(1, T0 + 1.0)
    assert snap.state_time_boot_ms == _boot_ms(T0 + 0.05 * 19)  # the genuine stream's newest
    assert snap.counters.clock_ahead == 20 and snap.counters.ignored_old == 0
    assert snap.counters.clock_restarts == 0 and snap.spoof_suspected
    assert tracker.implausible(1) == 20


@pytest.mark.parametrize("shed_s", [0.3, 0.15])
def test_a_link_that_sheds_its_delay_loses_no_report(shed_s: float) -> None:
    """A modem's buffer drains: the downlink falls from 300 ms to 300 ms - ``shed_s``, so
    stamps jump ahead of the reception times by what was shed. Every report is causal."""
    tracker, f = _timesync_mapped(rtt_s=0.6, uplink_floor_s=0.3)
    for k in range(40):
        t = T0 + 0.05 * k
        delay = 0.3 if k < 20 else 0.3 - shed_s
        f.position(t + delay, boot_ms=_boot_ms(t), pos=(0.0, 0.0, -10.0))
    snap = tracker.snapshot(1, T0 + 3.0)
    assert snap.counters.clock_ahead == 0 and snap.counters.ignored_old == 0
    assert snap.state_time_boot_ms == _boot_ms(T0 + 0.05 * 39)


def test_a_clock_that_really_moved_ahead_is_accepted_after_a_run_of_its_own() -> None:
    """The autopilot steps its clock 5 s ahead (or a simulator runs faster than real time):
    reports stay ahead of reception, consistent with each other, and nothing of the old
    clock comes. They are rejected until ``confirm_samples`` of them span a second, then the
    mapping is measured anew and the track goes on."""
    tracker, f = _timesync_mapped(rtt_s=0.004)
    for k in range(5):
        t = T0 + 0.1 * k
        f.position(t + 0.005, boot_ms=_boot_ms(t), pos=(0.0, 0.0, -10.0))
    accepted_at = None
    for k in range(5, 30):
        t = T0 + 0.1 * k
        f.position(t + 0.005, boot_ms=_boot_ms(t + 5.0), pos=(0.0, 0.0, -10.0))
        if accepted_at is None and tracker.snapshot(1, t).state_time_boot_ms == _boot_ms(t + 5.0):
            accepted_at = t
    snap = tracker.snapshot(1, T0 + 3.0)
    assert snap.counters.clock_restarts == 1
    assert accepted_at is not None and 1.0 <= accepted_at - (T0 + 0.5) <= 1.2
    assert snap.state_time_boot_ms == _boot_ms(T0 + 2.9 + 5.0)
    np.testing.assert_array_equal(snap.pos_ned_m, [0.0, 0.0, -10.0])


def test_a_burst_of_forged_frames_cannot_move_the_clock() -> None:
    """Twenty forged reports of one consistent clock 300 ms ahead, sent in one burst between
    two genuine ones: more than ``confirm_samples`` but spanning less than a second, so the
    clock mapping stays and the genuine stream goes on."""
    tracker, f = _timesync_mapped(rtt_s=0.004)
    f.position(T0 + 0.005, boot_ms=_boot_ms(T0), pos=(0.0, 0.0, -10.0))
    for j in range(20):
        rx = T0 + 0.01 + 0.001 * j
        f.position(rx, boot_ms=_boot_ms(rx + 0.3), pos=(0.0, 0.0, -10.0))
    f.position(T0 + 0.055, boot_ms=_boot_ms(T0 + 0.05), pos=(0.0, 0.0, -10.0))
    snap = tracker.snapshot(1, T0 + 0.1)
    assert snap.counters.clock_restarts == 0 and snap.counters.clock_ahead == 20
    assert snap.state_time_boot_ms == _boot_ms(T0 + 0.05)
    assert snap.boot_offset_source == "timesync"
