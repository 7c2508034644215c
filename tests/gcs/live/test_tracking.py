"""The tracking monitor (gcs.live.tracking): measured against commanded, per grid step."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.live.tracking import OVER_CAP, TrackingMonitor


def test_errors_are_against_the_command_for_the_measured_step() -> None:
    rng = np.random.default_rng(3)
    mon = TrackingMonitor(cap_h_m_s=4.0)
    planned = {k: (rng.normal(size=3), rng.normal(size=3)) for k in range(10, 20)}
    for k, (p, v) in planned.items():
        mon.commanded(k, p, v)
    offsets = rng.uniform(0.0, 0.5, size=10)
    for (k, (p, v)), d in zip(planned.items(), offsets, strict=True):
        mon.measured(k, p + np.array([d, 0.0, 0.0]), v)
        mon.measured(k, p + 9.0, v)  # the same step again: counted once
    mon.measured(99, np.zeros(3), np.zeros(3))  # no command for it: not compared
    s = mon.summary()
    assert s.compared_steps == 10
    assert s.max_pos_error_m == pytest.approx(offsets.max())
    assert s.rms_pos_error_m == pytest.approx(np.sqrt(np.mean(offsets**2)))
    assert s.max_vel_error_m_s == pytest.approx(0.0)


def test_speed_over_the_cap_is_counted() -> None:
    mon = TrackingMonitor(cap_h_m_s=3.0)
    limit = (1 + OVER_CAP) * 3.0
    for k, speed in enumerate([1.0, limit - 1e-6, limit + 1e-3, 5.0]):
        mon.measured(k, np.zeros(3), np.array([speed / np.sqrt(2), speed / np.sqrt(2), 9.0]))
    s = mon.summary()
    assert s.over_cap_steps == 2
    assert s.max_speed_h_m_s == pytest.approx(5.0)  # horizontal only: the 9 m/s down is not
    assert s.compared_steps == 0 and s.max_pos_error_m is None


def test_cap_must_be_positive() -> None:
    with pytest.raises(ValueError):
        TrackingMonitor(cap_h_m_s=0.0)
