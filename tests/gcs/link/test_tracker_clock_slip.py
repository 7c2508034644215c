"""A vehicle boot clock that slips against Unix time (a SITL slowed down under load).

With a shared clock (a Unix time that agrees with ours within the round trip)
SYSTEM_TIME gives the boot offset exactly, so the tracker
follows a slip from the next SYSTEM_TIME on (no median window to wait out):
measurement times, hence ages, stay right.
"""

from __future__ import annotations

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
