r"""A vehicle's boot clock mapped to ours by TIMESYNC (sans-I/O; module notes (b) 2 of
:mod:`gcs.link.tracker`, which owns one :class:`TimesyncClock` per vehicle).

A reply to our request ``(tc1 = 0, ts1 = t_send)`` comes back at ``t_rx`` with the
vehicle's boot clock ``tc1`` (PX4, ArduPilot). The vehicle read it between our request's
arrival and its reply's departure, i.e. at some instant in
``[t_send + u_min, t_rx - d_min]`` with the configured delay floors ``(u_min, d_min)``.

Offset
------
The offset ``t_ours - t_boot`` takes the earliest instant, ``t_send + u_min - tc1``: ages
are then never below what the link can have taken (with exact floors the offset is exact).
Estimate: the median over the last ``window`` replies (robust to one held-up reply). Its
error bound, the causality slack of the tracker's note (d), is the largest
``min(u_min, rtt)`` of the replies in use.

Slips
-----
A boot clock that *slips* (a simulator starved of CPU pauses its physics and its clock;
a clock stepped by the autopilot) is followed at the next reply, not after half a
window. Each reply bounds the offset to

.. math:: \left[t_{send} + e - tc_1,\; t_{rx} - \min(d_{min}, rtt - e) - tc_1\right],
   \qquad e = \min(u_{min}, rtt),

which holds the true offset whatever the delays were (given the floors). A reply whose
interval lies more than ``tol`` beyond the window's (above the window's smallest upper
end, or below its largest lower end; never so for a steady clock) is held back, out of
the window; the next reply confirms the slip when it lies beyond the window the same way
and agrees with the first within ``tol`` (one reply held up on our side, with floors
above the round trip, is not a slip), or refutes it otherwise. On a confirmed slip the
window restarts from the two replies that showed it and the slip is counted.
"""

from __future__ import annotations

import statistics
from collections import deque

TimesyncSample = tuple[float, float, float]
"""One reply: ``(t_send, t_rx, tc1)``, s (ours, ours, the vehicle's boot clock)."""


def offset_bounds(sample: TimesyncSample, floors_s: tuple[float, float]) -> tuple[float, float]:
    """The offsets ``[lo, hi]`` (s) one reply allows with the delay floors
    ``(uplink, downlink)`` (module docstring, "Slips"): the vehicle read ``tc1`` no earlier
    than ``t_send + min(u_min, rtt)`` and no later than ``t_rx`` less the downlink floor,
    as far as the round trip leaves room for it."""
    t_send, t_rx, tc1 = sample
    rtt = t_rx - t_send
    early = min(floors_s[0], rtt)
    late = min(floors_s[1], rtt - early)
    return t_send + early - tc1, t_rx - late - tc1


class TimesyncClock:
    """The TIMESYNC replies of one vehicle's boot clock and the offset they give.

    Parameters
    ----------
    window : int
        Replies the offset is the median of.
    """

    __slots__ = ("_cache", "_run", "samples", "slips")

    def __init__(self, window: int) -> None:
        self.samples: deque[TimesyncSample] = deque(maxlen=window)
        """The replies in use, oldest first."""
        self.slips = 0
        """Confirmed slips (:attr:`gcs.link.snapshot.LinkCounters.clock_slips`)."""
        self._run: list[TimesyncSample] = []  # replies beyond the window, unconfirmed
        self._cache: tuple[float, float, float] | None = None  # (floor, offset, slack)

    @property
    def suspect(self) -> bool:
        """Whether a reply showed a slip and waits for the next one to confirm it."""
        return bool(self._run)

    def clear(self) -> None:
        """Forget every reply (the vehicle rebooted, or its clock is mapped anew)."""
        self.samples.clear()
        self._run.clear()
        self._cache = None

    def add(
        self,
        sample: TimesyncSample,
        floors_s: tuple[float, float],
        tol_s: float,
        *,
        watch: bool = True,
    ) -> bool:
        """Take one reply; whether it confirmed a slip (the window then restarted from the
        replies that showed it; module docstring, "Slips"). ``watch=False`` (another source
        maps the clock): the reply is kept without looking for a slip."""
        self._cache = None
        if not watch or not self.samples:
            self._run.clear()
            self.samples.append(sample)
            return False
        lo, hi = offset_bounds(sample, floors_s)
        bounds = [offset_bounds(x, floors_s) for x in self.samples]
        lo_w = max(b[0] for b in bounds)
        hi_w = min(b[1] for b in bounds)
        side = 1 if lo > hi_w + tol_s else -1 if hi < lo_w - tol_s else 0
        run = self._run
        if side == 0:
            run.clear()
            self.samples.append(sample)
            return False
        if run:
            lo0, hi0 = offset_bounds(run[0], floors_s)
            same_side = (lo0 > hi_w + tol_s) if side > 0 else (hi0 < lo_w - tol_s)
            if not same_side or lo > hi0 + tol_s or hi < lo0 - tol_s:
                run.clear()  # not the same new clock: start over from this reply
        run.append(sample)
        if len(run) < 2:
            return False  # held back until confirmed or refuted
        self.samples.clear()
        self.samples.extend(run)
        run.clear()
        self.slips += 1
        return True

    def offset(self, uplink_floor_s: float) -> tuple[float, float] | None:
        """The offset ``t_ours - t_boot`` and its error bound (the causality slack), s;
        None without a reply (module docstring, "Offset")."""
        if not self.samples:
            return None
        cached = self._cache
        if cached is None or cached[0] != uplink_floor_s:  # a new reply or new floors
            # the vehicle read tc1 no earlier than our request could have arrived, and at
            # most min(floor, rtt) before the instant the offset puts it at
            early = [min(uplink_floor_s, t_rx - t_send) for t_send, t_rx, _ in self.samples]
            offset = statistics.median(
                t_send + e - tc1 for (t_send, _, tc1), e in zip(self.samples, early, strict=True)
            )
            cached = self._cache = (uplink_floor_s, offset, max(early))
        return cached[1], cached[2]
