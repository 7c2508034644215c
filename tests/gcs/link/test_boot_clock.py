"""TIMESYNC replies and the boot-clock offset they give (gcs.link.boot_clock)."""

from __future__ import annotations

import numpy as np

from gcs.link.boot_clock import TimesyncClock, offset_bounds

TRUE_OFFSET_S = 1.79e9


def reply(
    rng: np.random.Generator, t_send: float, offset_s: float, floors_s: tuple[float, float]
) -> tuple[float, float, float]:
    """A reply whose uplink and downlink are at least the floors (random beyond them)."""
    up = floors_s[0] + rng.exponential(0.02)
    down = floors_s[1] + rng.exponential(0.02)
    t_read = t_send + up
    return (t_send, t_read + down, t_read - offset_s)


def steady_clock(
    rng: np.random.Generator, window: int, floors_s: tuple[float, float]
) -> TimesyncClock:
    """A clock whose window is full of replies of the true offset, one a second from 10 s."""
    clock = TimesyncClock(window)
    for i in range(window):
        clock.add(reply(rng, 10.0 + i, TRUE_OFFSET_S, floors_s), floors_s, 0.01)
    return clock


def test_every_reply_bounds_the_true_offset() -> None:
    """Whatever the delays above the floors, the true offset lies in a reply's bounds."""
    rng = np.random.default_rng(0)
    for floors in ((0.0, 0.0), (0.05, 0.1), (0.3, 0.0)):
        for i in range(500):
            lo, hi = offset_bounds(reply(rng, 100.0 + i, TRUE_OFFSET_S, floors), floors)
            assert lo - 1e-6 <= TRUE_OFFSET_S <= hi + 1e-6


def test_a_steady_clock_is_never_suspect_and_its_offset_within_the_floor_error() -> None:
    rng = np.random.default_rng(1)
    floors = (0.02, 0.02)
    clock = TimesyncClock(16)
    for i in range(300):
        assert not clock.add(reply(rng, 10.0 + i, TRUE_OFFSET_S, floors), floors, 0.01)
        assert not clock.suspect
        got = clock.offset(floors[0])
        assert got is not None
        offset, _ = got
        # the offset puts the read at the earliest instant the floors allow: never later
        # than the true one
        assert offset <= TRUE_OFFSET_S + 1e-6
    assert clock.slips == 0


def test_a_slip_is_held_back_then_confirmed_and_the_window_restarts() -> None:
    rng = np.random.default_rng(2)
    floors = (0.0, 0.0)
    clock = steady_clock(rng, 16, floors)
    slipped = TRUE_OFFSET_S + 0.2  # the boot clock paused for 0.2 s
    assert not clock.add(reply(rng, 30.0, slipped, floors), floors, 0.01)
    assert clock.suspect and len(clock.samples) == 16  # held back, out of the window
    assert clock.add(reply(rng, 31.0, slipped, floors), floors, 0.01)
    assert not clock.suspect and clock.slips == 1 and len(clock.samples) == 2
    got = clock.offset(0.0)
    assert got is not None and abs(got[0] - slipped) < 0.2


def test_without_watching_a_reply_beyond_the_window_is_just_kept() -> None:
    rng = np.random.default_rng(3)
    floors = (0.0, 0.0)
    clock = steady_clock(rng, 4, floors)
    assert not clock.add(reply(rng, 20.0, TRUE_OFFSET_S + 1.0, floors), floors, 0.01, watch=False)
    assert not clock.suspect and clock.samples[-1][0] == 20.0
