"""Per-vehicle state from telemetry events: liveness, mode, newest state, loss and delays.

Sans-I/O: events come in with their receive time (``rx_time_s``, Unix s) and
every query takes ``now_s``; there is no clock in here, so a test drives it
with a fake clock.

What is tracked, per system id
------------------------------
- HEARTBEAT of the autopilot component (``autopilot != MAV_AUTOPILOT_INVALID``):
  vehicle type, autopilot, raw ``base_mode``/``custom_mode``, the decoded mode
  name (:func:`gcs.link.events.decode_mode`), armed; the vehicle is *stale*
  when its last such heartbeat is older than ``stale_after_s`` (3 s).
  Heartbeats of other ground stations (``MAV_TYPE_GCS``) are not vehicles.
  A change of mode or armed state is believed only when the next heartbeat repeats it
  (one forged heartbeat between genuine ones changes nothing; counted,
  ``unconfirmed_modes``); the ground link feeds only heartbeats from the sysid's route
  (:meth:`gcs.link.transport.LinkSet.route_of`) and counts the others here
  (:meth:`VehicleTracker.off_route`).
- Newest LOCAL_POSITION_NED and ATTITUDE with vehicle time and receive time.
  An older packet (reordered on the link) never replaces a newer one: the
  vehicle timestamps are compared (``time_boot_ms``), except for a jump back
  that no reordering explains, which is a reboot and resets the state: more than
  ``reboot_jump_ms``, or a frame that would have been on its way longer than
  ``max_reorder_s`` (received that long after the newer one, less its stamp's lead; a
  vehicle that restarts after a few seconds of uptime).
- Loss from the 8-bit frame sequence per (sysid, compid): a forward jump of
  ``d`` in 1..128 counts ``d - 1`` lost frames; a backward jump is a late
  (reordered) frame and takes one back from "lost".
- Message rates per message name over windows of ``rate_window_s``.
- Delays, see below.

Delay and clock estimates
-------------------------
(a) Round trip by TIMESYNC: we send ``tc1 = 0, ts1 = t_send`` (ns, our clock);
    the reply echoes ts1, so ``rtt = t_rx - ts1``. Only replies to requests we
    registered with :meth:`VehicleTracker.timesync_sent` count (another GCS's
    replies would be in its clock). Estimate: the median of the last
    ``window`` samples (robust to a late reply); the newest is kept too.
(b) Vehicle boot clock -> our clock, ``t_ours = boot_offset_s + time_boot_ms / 1e3``.
    One-way delays cannot be observed without a common clock (only their sum, the
    round trip); so a vehicle's clock is mapped to ours as follows, best first:

    1. SYSTEM_TIME's Unix time, only while it *agrees* with ours: its one-way delay
       ``t_rx - time_unix_usec / 1e6`` lies in ``[-tol, rtt + tol]`` (``tol``:
       ``unix_agree_tol_s``; a round trip must be known). Then
       ``boot_offset = time_unix_usec / 1e6 - time_boot_ms / 1e3`` exactly (the newest
       sample, no median: a slipping vehicle clock is followed). A Unix time that
       disagrees (ArduPilot SITL's is its simulated GPS clock, seconds off ours) is
       never used (counted, ``unix_disagree``), and three in a row void the mapping an
       earlier one gave.
    2. TIMESYNC, when ``tc1`` is a boot-based clock (PX4, ArduPilot): the vehicle
       read ``tc1`` between our request's arrival and its reply's departure; the offset
       puts it at the earliest instant the delay floors allow
       (:meth:`VehicleTracker.set_delay_floors`, default 0), median of the last
       ``window`` replies; a boot clock that slips is followed at the next reply
       (:mod:`gcs.link.boot_clock`; the downlink and uplink samples measured with the old
       mapping are then dropped, counted ``clock_slips``). While a reply waits for its
       confirmation, :meth:`VehicleTracker.clock_suspect` says so: the ground link asks
       again at once rather than at its next period.
    3. SYSTEM_TIME's receive time less the largest downlink the round trip and the
       floors allow, ``max(d_min, rtt - u_min)`` (``d_min`` without a round trip).

    With it the *age* of every measurement is known,
    ``age = now - (boot_offset_s + time_boot_ms / 1e3)``, and the downlink delay is
    measured on every LOCAL_POSITION_NED: ``t_rx - (boot_offset_s + time_boot_ms / 1e3)``
    (median of the last ``window``).
(c) Uplink from the echoed setpoint: the GCS registers each setpoint it sends
    (:meth:`VehicleTracker.setpoint_sent`); a setpoint whose values differ
    from the previous one is a *marker*. The first POSITION_TARGET_LOCAL_NED
    echo carrying a marker's values (within float32 rounding), mapped to our
    clock by (b), gives ``uplink = t_echo - t_send``. Limits: the echo's
    timestamp is when the vehicle *reported* the target, not when it applied
    it, so the estimate is an upper bound, late by up to one echo period
    (e.g. 0.1 s at 10 Hz) plus the vehicle's control period; it inherits the
    error of the boot offset; a constant setpoint gives no new samples; and
    it needs a firmware that echoes the raw setpoint (ArduCopter GUIDED and
    PX4 OFFBOARD stream POSITION_TARGET_LOCAL_NED; a controller that rewrites
    the target defeats the matching, which then just yields no sample).
(d) Stamps: causality. No report is received before it was measured: mapped to our
    clock by (b), a stamp must satisfy ``boot_offset_s + time_boot_ms / 1e3 <= t_rx +
    slack``, where the slack is the offset's own error bound (Unix time: the agreement
    tolerance; TIMESYNC: the offset puts the vehicle's read of ``tc1`` at the earliest
    instant the floors allow, at most ``min(uplink floor, rtt)`` before the true one,
    the largest over the samples in use) plus ``_AHEAD_MARGIN_S``. So a vehicle clock
    may jump forward by at most the measured downlink delay plus that slack: a link whose
    delay shrinks (a modem's buffer draining) sheds at most the delay it had, while a
    forged stamp 300 ms ahead of the genuine stream on a fast link is rejected, counted
    (``clock_ahead``) and flags the vehicle ``spoof_suspected``. A stream whose clock
    really moved ahead (a simulator run faster than real time, a clock stepped by the
    autopilot) is re-accepted after ``confirm_samples`` reports ahead, consistent with each
    other and spanning ``_RUN_SPAN_S`` of reception time with no causal report between
    them; then the clock mapping is void and measured anew (``clock_restarts``). With
    only receive times to map the clock (no TIMESYNC reply, no agreeing Unix time) the
    test would be circular; there a vehicle time further ahead of the last one than the
    time between the two receptions allows (at up to ``_MAX_CLOCK_RATE`` times our clock,
    plus ``reboot_jump_ms``) is ignored. A forged stamp within the slack is kept out by
    the reachability gate (e) when its position is not the vehicle's; a clock that went
    back (a reboot) is believed only after ``confirm_samples`` samples of the new clock
    with none of the old one between them, so one forged frame cannot fake a reboot.
(e) Reachability gate: a LOCAL_POSITION_NED outside the set the track can reach since
    its newest accepted report (bounded acceleration ``plausible_acc_m_s2``, each report
    within its noise bound) is physically impossible: it is rejected and counted
    (``implausible``; ``spoof_suspected`` in the snapshot for
    :data:`SPOOF_FLAG_S`), and the track goes on from accepted reports. A run of
    ``confirm_samples`` rejected reports consistent with each other and with nothing of
    the old track between them is a new track (an EKF reset), counted in
    ``track_resets``. The bound is physical, not the intruder model's: a real vehicle
    that out-accelerates the model is not thrown away (the method's sets would then be
    wrong, which the gate must not hide). Without signing this is what stands between a
    forged report and the planner; signing rejects forged frames before any of this.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home
from gcs.link.boot_clock import TimesyncClock
from gcs.link.events import (
    AdsbVehicle,
    Attitude,
    BatteryStatus,
    BootTimedEvent,
    CommandAck,
    ExtendedSysState,
    GlobalPositionInt,
    GpsGlobalOrigin,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    OtherMessage,
    ParamValue,
    PositionTargetLocalNed,
    StatusText,
    SysStatus,
    SystemTime,
    TelemetryEvent,
    Timesync,
)
from gcs.link.snapshot import LinkCounters, VehicleSnapshot
from gcs.link.world import VehicleOrigin

__all__ = [
    "SPOOF_FLAG_S",
    "LinkCounters",
    "TrackerConfig",
    "VehicleSnapshot",
    "VehicleTracker",
]

_MSG_NAMES: dict[type, str] = {
    Heartbeat: "HEARTBEAT",
    LocalPositionNed: "LOCAL_POSITION_NED",
    Attitude: "ATTITUDE",
    GlobalPositionInt: "GLOBAL_POSITION_INT",
    HomePosition: "HOME_POSITION",
    GpsGlobalOrigin: "GPS_GLOBAL_ORIGIN",
    SysStatus: "SYS_STATUS",
    ExtendedSysState: "EXTENDED_SYS_STATE",
    PositionTargetLocalNed: "POSITION_TARGET_LOCAL_NED",
    SystemTime: "SYSTEM_TIME",
    Timesync: "TIMESYNC",
    CommandAck: "COMMAND_ACK",
    ParamValue: "PARAM_VALUE",
    AdsbVehicle: "ADSB_VEHICLE",
    BatteryStatus: "BATTERY_STATUS",
    StatusText: "STATUSTEXT",
}
SPOOF_FLAG_S = 5.0
"""A vehicle is shown ``spoof_suspected`` this long after a rejected report, s."""
_ACKS_KEPT = 8
"""COMMAND_ACKs kept per command and vehicle, other ground stations' among them
(:meth:`VehicleTracker.last_ack`)."""
_UNIX_DISAGREE_VOIDS = 3
"""SYSTEM_TIMEs in a row whose Unix time disagrees with ours that void the mapping an earlier
one gave (a single one is only not used: the round trip may lag a link that got slower)."""
_UNIX_EPOCH_2001_S = 1e9  # a clock reading above this is a Unix time, not a time since boot


_MAX_CLOCK_RATE = 100.0
"""How much faster than our clock a vehicle clock may run (a simulator's speed-up)."""
_AHEAD_MARGIN_S = 0.025
"""Slack of the causality test (module notes (d)) beyond the boot offset's own error bound:
millisecond stamps, and a vehicle clock that runs a little fast between TIMESYNC samples, s."""
_RUN_SPAN_S = 1.0
"""A run of samples that restarts a stream (a clock ahead of ours) must span this long in
reception time, s: a genuine stream interrupts a burst of forged frames well before."""


@dataclass(frozen=True, kw_only=True, slots=True)
class TrackerConfig:
    """Tracker settings.

    Attributes
    ----------
    stale_after_s : float
        A vehicle without an autopilot heartbeat for longer than this is stale (s):
        what ``GET /vehicles`` shows. A mission has its own, longer limit before it
        gives the controlled vehicle up (:attr:`gcs.live.config.RunnerConfig.stale_limit_s`).
    window : int
        Samples kept for each robust (median) delay / offset estimate.
    rate_window_s : float
        Length of the message-rate counting window (s).
    reboot_jump_ms : int
        A vehicle clock that goes back by more than this is a reboot (ms).
    max_reorder_s : float
        A frame stamped ``J`` before the newest one and received ``G`` after it would
        have been on its way at least ``G + J`` longer than that one; beyond this (s) it
        is no reordered frame but a clock that went back, a reboot.
    shared_clock : bool
        The vehicle's Unix time (SYSTEM_TIME) may be our clock (same machine or
        synchronised clocks); it is used only while it agrees with ours within the
        round trip (module notes (b) 1). False: never.
    unix_agree_tol_s : float
        Slack of that agreement test, s (receive-time stamping and clock resolution).
    max_rtt_s : float
        TIMESYNC replies with a larger round trip are discarded (s).
    setpoint_memory : int
        Setpoint markers remembered per vehicle for the uplink estimate.
    clock_slip_tol_s : float
        How far a TIMESYNC reply's offset interval may lie beyond the window's before it
        is a slip of the vehicle's clock (s, module notes (b) 2): above the spread a
        link's jitter gives the window's largest lower end.
    confirm_samples : int
        A vehicle clock that went back (a reboot) or a position track that jumped (an EKF
        reset) is believed only after this many self-consistent samples in a row with no
        sample of the old stream between them: one forged frame can neither fake a reboot
        nor move a track.
    plausible_acc_m_s2, position_noise_m, velocity_noise_m_s : float
        The reachability gate on LOCAL_POSITION_NED (module notes (e)): the largest
        acceleration a vehicle's reports may imply, and the noise bound of each report.
    """

    stale_after_s: float = 3.0
    window: int = 16
    rate_window_s: float = 1.0
    reboot_jump_ms: int = 10_000
    max_reorder_s: float = 2.0
    shared_clock: bool = True
    unix_agree_tol_s: float = 0.005
    max_rtt_s: float = 10.0
    clock_slip_tol_s: float = 0.010
    setpoint_memory: int = 256
    confirm_samples: int = 5
    plausible_acc_m_s2: float = 20.0
    position_noise_m: float = 0.5
    velocity_noise_m_s: float = 0.5

    def __post_init__(self) -> None:
        if self.confirm_samples < 1:
            raise ValueError("confirm_samples must be >= 1")
        for name in ("plausible_acc_m_s2", "position_noise_m", "velocity_noise_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v}")
        names = (
            "stale_after_s",
            "rate_window_s",
            "max_rtt_s",
            "max_reorder_s",
            "unix_agree_tol_s",
            "clock_slip_tol_s",
        )
        for name in names:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        if self.window < 1 or self.setpoint_memory < 1 or self.reboot_jump_ms < 0:
            raise ValueError("window and setpoint_memory must be >= 1, reboot_jump_ms >= 0")


def _readonly(values: Sequence[float]) -> np.ndarray:
    arr = np.array(values, dtype=np.float64)
    arr.flags.writeable = False
    return arr


def _median(samples: deque[float]) -> float | None:
    return statistics.median(samples) if samples else None


def _plausible(old: LocalPositionNed, new: LocalPositionNed, cfg: TrackerConfig) -> bool:
    r"""Whether ``new`` lies in the reachable set of ``old`` (module notes (e)).

    Over :math:`\Delta t` (vehicle clock) under :math:`\lVert a \rVert \le a_{max}`
    (Eq. 2.4's double integrator, every acceleration bounded):
    :math:`\lVert p_1 - p_0 - v_0 \Delta t \rVert \le \tfrac12 a_{max} \Delta t^2 + 2 r_p`
    and :math:`\lVert v_1 - v_0 \rVert \le a_{max} \Delta t + 2 r_v`, each report within
    its noise bound :math:`r_p`, :math:`r_v` of the truth.
    """
    dt = max(0.0, (new.time_boot_ms - old.time_boot_ms) * 1e-3)
    a = cfg.plausible_acc_m_s2
    p0, v0, p1, v1 = old.pos_ned_m, old.vel_ned_m_s, new.pos_ned_m, new.vel_ned_m_s
    dp = math.dist(p1, tuple(p + v * dt for p, v in zip(p0, v0, strict=True)))
    dv = math.dist(v1, v0)
    return (
        dp <= 0.5 * a * dt * dt + 2.0 * cfg.position_noise_m
        and dv <= a * dt + 2.0 * cfg.velocity_noise_m_s
    )


def _mode_key(hb: Heartbeat) -> tuple[int, int, int, bool]:
    """What a change of needs a repeat: autopilot, vehicle type, custom mode, armed."""
    return (hb.autopilot, hb.mav_type, hb.custom_mode, hb.armed)


def _close(a: tuple[float, ...] | None, b: tuple[float, ...] | None) -> bool:
    # float32 round trip on the wire: relative 6e-8; allow 1e-6 relative + 1e-4 absolute
    if a is None or b is None:
        return a is b
    return all(abs(x - y) <= 1e-4 + 1e-6 * abs(x) for x, y in zip(a, b, strict=True))


class _Vehicle:
    __slots__ = (
        "ack",
        "ahead_run",
        "attitude",
        "battery",
        "clock_ahead",
        "clock_restarts",
        "downlink",
        "duplicates",
        "ext_state",
        "global_pos",
        "heartbeat",
        "home",
        "ignored_old",
        "implausible",
        "implausible_rx_s",
        "last_any_rx_s",
        "last_heartbeat_rx_s",
        "last_setpoint",
        "markers",
        "mode_pending",
        "off_route",
        "origin",
        "params",
        "position",
        "position_run",
        "rates",
        "reboot_run",
        "reboots",
        "rtt",
        "rtt_last",
        "rx_offsets",
        "seq",
        "status_texts",
        "sys_status",
        "system_time",
        "timesync",
        "timesync_unmatched",
        "track_resets",
        "unconfirmed_modes",
        "unconfirmed_reboots",
        "unix_disagree",
        "unix_disagree_run",
        "unix_offset",
        "uplink",
        "uplink_samples",
    )

    def __init__(self, cfg: TrackerConfig) -> None:
        w = cfg.window
        self.heartbeat: Heartbeat | None = None
        """The newest heartbeat of the believed mode and armed state."""
        self.mode_pending: Heartbeat | None = None
        """A heartbeat of another mode or armed state, waiting for its repeat."""
        self.unconfirmed_modes = 0
        self.off_route = 0
        self.last_heartbeat_rx_s: float | None = None
        self.last_any_rx_s: float | None = None
        self.position: LocalPositionNed | None = None
        self.attitude: Attitude | None = None
        self.global_pos: GlobalPositionInt | None = None
        self.home: HomePosition | None = None
        self.origin: GpsGlobalOrigin | None = None
        self.sys_status: SysStatus | None = None
        self.ext_state: ExtendedSysState | None = None
        self.battery: BatteryStatus | None = None
        self.system_time: SystemTime | None = None
        self.ack: dict[int, deque[CommandAck]] = {}
        self.params: dict[str, ParamValue] = {}
        self.status_texts: deque[StatusText] = deque(maxlen=32)
        self.seq: dict[int, list[int]] = {}  # compid -> [last, received, lost, reordered]
        self.rates: dict[str, list[float]] = {}  # name -> [window start, count, rate]
        self.rtt: deque[float] = deque(maxlen=w)
        self.rtt_last: float | None = None
        self.unix_offset: float | None = None  # from the newest Unix time that agreed
        self.timesync = TimesyncClock(w)
        self.rx_offsets: deque[float] = deque(maxlen=w)
        self.unix_disagree = 0
        self.unix_disagree_run = 0
        self.downlink: deque[float] = deque(maxlen=w)
        self.uplink: deque[float] = deque(maxlen=w)
        self.markers: deque[tuple[float, tuple[Any, ...]]] = deque(maxlen=cfg.setpoint_memory)
        self.last_setpoint: tuple[Any, ...] | None = None
        self.duplicates = 0
        self.ignored_old = 0
        self.reboots = 0
        self.reboot_run: list[int] = []  # boot ms of the samples of a clock that went back
        self.unconfirmed_reboots = 0
        self.position_run: list[LocalPositionNed] = []  # rejected, self-consistent so far
        self.implausible = 0
        self.implausible_rx_s: float | None = None
        self.track_resets = 0
        self.ahead_run: list[tuple[int, float]] = []  # (boot ms, rx s) of reports ahead
        self.clock_ahead = 0
        self.clock_restarts = 0
        self.timesync_unmatched = 0
        self.uplink_samples = 0

    def reset_clock(self) -> None:
        """After a reboot: vehicle time restarted, so every clock mapping is void."""
        self.position = None
        self.attitude = None
        self.global_pos = None
        self.system_time = None
        self.origin = None  # a restarted EKF sets its origin anew
        self.home = None
        self.void_mapping()
        self.reboots += 1

    def void_mapping(self) -> None:
        """Forget how the vehicle clock maps to ours; it is measured anew (module notes (b))."""
        self.unix_offset = None
        self.timesync.clear()
        self.rx_offsets.clear()
        self.ahead_run.clear()

    def causal_offset(self, uplink_floor_s: float, unix_tol_s: float) -> tuple[float, float] | None:
        """The boot offset and how far ahead of its reception a report may seem by the
        offset's error, s (module notes (d)); None when only receive times map the clock
        (or nothing does)."""
        offset, source = self.boot_offset(uplink_floor_s)
        if offset is None or source == "receive_time":
            return None
        if source == "system_time":
            return offset, unix_tol_s + _AHEAD_MARGIN_S
        timed = self.timesync.offset(uplink_floor_s)
        assert timed is not None  # boot_offset just used it
        return offset, timed[1] + _AHEAD_MARGIN_S

    def boot_offset(self, uplink_floor_s: float) -> tuple[float | None, str | None]:
        """The boot clock's offset to ours and its source (module notes (b))."""
        if self.unix_offset is not None:
            return self.unix_offset, "system_time"
        timed = self.timesync.offset(uplink_floor_s)
        if timed is not None:
            return timed[0], "timesync"
        if self.rx_offsets:
            return statistics.median(self.rx_offsets), "receive_time"
        return None, None


class VehicleTracker:
    """Latest state and link health of every vehicle seen (see the module docstring).

    Feed it with :meth:`ingest` (every event from the codec), tell it what the
    GCS sent (:meth:`timesync_sent`, :meth:`setpoint_sent`), and read
    :meth:`snapshot` / :meth:`snapshots`.
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        self._vehicles: dict[int, _Vehicle] = {}
        self._other_gcs: dict[int, float] = {}
        self._pending_timesync: dict[int, set[int]] = {}  # ts1 (ns) -> sysids that replied
        self._floors_s = (0.0, 0.0)  # (uplink, downlink) delay floors, module notes (b)
        self._dispatch: dict[type, Callable[[_Vehicle, Any], None]] = {
            Heartbeat: self._on_heartbeat,
            LocalPositionNed: self._on_position,
            Attitude: self._on_attitude,
            GlobalPositionInt: self._on_global,
            HomePosition: self._on_home,
            GpsGlobalOrigin: self._on_origin,
            SysStatus: self._on_sys_status,
            ExtendedSysState: self._on_ext_state,
            PositionTargetLocalNed: self._on_target,
            SystemTime: self._on_system_time,
            Timesync: self._on_timesync,
            CommandAck: self._on_ack,
            ParamValue: self._on_param,
            BatteryStatus: self._on_battery,
            StatusText: self._on_statustext,
        }

    # ----------------------------------------------------------------- input
    def ingest(self, event: TelemetryEvent) -> None:
        """Update the state of ``event.sysid`` with one decoded event."""
        cls = type(event)
        if cls is Heartbeat and isinstance(event, Heartbeat) and event.is_gcs:
            self._other_gcs[event.sysid] = event.rx_time_s
            return
        if cls is AdsbVehicle:  # traffic seen by a vehicle, not the vehicle itself
            return
        veh = self._vehicles.get(event.sysid)
        if veh is None:
            veh = self._vehicles[event.sysid] = _Vehicle(self.config)
        rx = event.rx_time_s
        veh.last_any_rx_s = rx
        # sequence loss per (sysid, compid)
        s = veh.seq.get(event.compid)
        if s is None:
            veh.seq[event.compid] = [event.seq, 1, 0, 0]
        else:
            delta = (event.seq - s[0]) & 0xFF
            s[1] += 1
            if delta == 0:
                veh.duplicates += 1
            elif delta <= 128:
                s[2] += delta - 1
                s[0] = event.seq
            else:  # a late frame: it was counted lost when its successor arrived
                s[3] += 1
                if s[2] > 0:
                    s[2] -= 1
        # message rate
        if isinstance(event, OtherMessage):
            name = event.msg_type
        else:
            name = _MSG_NAMES.get(cls, cls.__name__)
        r = veh.rates.get(name)
        if r is None:
            veh.rates[name] = [rx, 1.0, 0.0]
        else:
            if rx - r[0] >= self.config.rate_window_s:
                r[2] = r[1] / (rx - r[0])
                r[0] = rx
                r[1] = 0.0
            r[1] += 1.0
        handler = self._dispatch.get(cls)
        if handler is not None:
            handler(veh, event)

    def ingest_all(self, events: Sequence[TelemetryEvent]) -> None:
        """:meth:`ingest` each event in order."""
        for e in events:
            self.ingest(e)

    def set_delay_floors(self, uplink_s: float, downlink_s: float) -> None:
        """The least the uplink and the downlink can take, s (a mission's configured delays):
        how the round trip is split when no clock is shared (module notes (b))."""
        if not (math.isfinite(uplink_s) and math.isfinite(downlink_s)):
            raise ValueError("delay floors must be finite")
        self._floors_s = (max(0.0, float(uplink_s)), max(0.0, float(downlink_s)))

    def timesync_sent(self, ts1_ns: int) -> None:
        """Register a TIMESYNC request we sent (its ``ts1``, ns of our clock)."""
        self._pending_timesync[int(ts1_ns)] = set()
        if len(self._pending_timesync) > 64:
            self._pending_timesync.pop(next(iter(self._pending_timesync)))

    def last_heard(self, sysid: int) -> float | None:
        """Receive time of the newest event of ``sysid`` taken in (None: never heard)."""
        veh = self._vehicles.get(sysid)
        return None if veh is None else veh.last_any_rx_s

    def timesync_answered(self, ts1_ns: int, sysid: int) -> bool:
        """Whether ``sysid`` replied to our TIMESYNC request ``ts1_ns`` (False for a request
        no longer remembered: the 64 newest are)."""
        return sysid in self._pending_timesync.get(int(ts1_ns), ())

    def clock_suspect(self, sysid: int) -> bool:
        """Whether a TIMESYNC reply of ``sysid`` showed its boot clock slipped and waits for
        the next reply to confirm it (module notes (b) 2): worth asking again at once."""
        veh = self._vehicles.get(sysid)
        return veh is not None and veh.timesync.suspect

    def setpoint_sent(
        self,
        sysid: int,
        *,
        send_time_s: float,
        pos_ned_m: Sequence[float] | None = None,
        vel_ned_m_s: Sequence[float] | None = None,
        acc_ned_m_s2: Sequence[float] | None = None,
    ) -> None:
        """Register a SET_POSITION_TARGET_LOCAL_NED we sent at ``send_time_s`` (our clock)."""
        veh = self._vehicles.get(sysid)
        if veh is None:
            veh = self._vehicles[sysid] = _Vehicle(self.config)
        key = tuple(
            None if g is None else tuple(float(x) for x in g)
            for g in (pos_ned_m, vel_ned_m_s, acc_ned_m_s2)
        )
        last = veh.last_setpoint
        if last is None or not all(_close(a, b) for a, b in zip(key, last, strict=True)):
            veh.markers.append((float(send_time_s), key))
        veh.last_setpoint = key

    # ----------------------------------------------------------------- handlers
    def _newer(self, veh: _Vehicle, old_ms: int | None, new_ms: int, rx_gap_s: float = 0.0) -> bool:
        """Whether a message stamped ``new_ms`` replaces one stamped ``old_ms``.

        A forward jump of the vehicle clock far beyond the time between the two
        receptions (``rx_gap_s``, at up to :data:`_MAX_CLOCK_RATE` times our clock,
        a simulator's speed-up, plus ``reboot_jump_ms``) is a corrupt or spoofed
        stamp: it is ignored and counted, so it can neither replace the state nor
        make the next genuine message look like a reboot.
        """
        cfg = self.config
        if old_ms is None:
            return True
        if new_ms > old_ms:
            allowed_ms = max(rx_gap_s, 0.0) * 1e3 * _MAX_CLOCK_RATE + cfg.reboot_jump_ms
            if new_ms - old_ms > allowed_ms:
                veh.ignored_old += 1
                return False
            veh.reboot_run.clear()  # the old clock goes on: no reboot
            return True
        jump_ms = old_ms - new_ms
        if jump_ms > cfg.reboot_jump_ms or max(rx_gap_s, 0.0) + 1e-3 * jump_ms > cfg.max_reorder_s:
            run = veh.reboot_run
            if run and not run[-1] - 100 <= new_ms <= run[-1] + 2000:
                run.clear()  # not the same new clock
            run.append(new_ms)
            if len(run) < cfg.confirm_samples:
                veh.unconfirmed_reboots += 1
                return False
            run.clear()
            veh.reset_clock()
            return True
        veh.ignored_old += 1
        return False

    def _causal(self, veh: _Vehicle, ev: BootTimedEvent) -> bool:
        """Whether ``ev`` was received after it was measured (module notes (d)); a run of
        reports ahead that is a stream of its own moves the clock mapping."""
        mapped = veh.causal_offset(self._floors_s[0], self.config.unix_agree_tol_s)
        run = veh.ahead_run
        if mapped is None or mapped[0] + ev.time_boot_ms * 1e-3 <= ev.rx_time_s + mapped[1]:
            run.clear()
            return True
        if run:
            last_ms, last_rx = run[-1]
            allowed_ms = max(ev.rx_time_s - last_rx, 0.0) * 1e3 * _MAX_CLOCK_RATE + 100
            if not -100 <= ev.time_boot_ms - last_ms <= allowed_ms:
                run.clear()  # not one stream: forged frames of another clock among them
        run.append((ev.time_boot_ms, ev.rx_time_s))
        if len(run) >= self.config.confirm_samples and run[-1][1] - run[0][1] >= _RUN_SPAN_S:
            veh.void_mapping()  # the clock really is ahead: measure its mapping anew
            veh.clock_restarts += 1
            return True
        veh.clock_ahead += 1
        veh.implausible_rx_s = ev.rx_time_s
        return False

    def _replaces(self, veh: _Vehicle, old: BootTimedEvent | None, ev: BootTimedEvent) -> bool:
        """:meth:`_newer` for ``ev`` against the event it would replace (None: none yet), once
        ``ev`` passed :meth:`_causal`."""
        if not self._causal(veh, ev):
            return False
        if old is None:
            return self._newer(veh, None, ev.time_boot_ms)
        return self._newer(veh, old.time_boot_ms, ev.time_boot_ms, ev.rx_time_s - old.rx_time_s)

    def _on_heartbeat(self, veh: _Vehicle, ev: Heartbeat) -> None:
        if ev.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return  # a camera, gimbal ...: not the autopilot
        veh.last_heartbeat_rx_s = ev.rx_time_s
        believed, pending = veh.heartbeat, veh.mode_pending
        key = _mode_key(ev)
        if pending is not None and key == _mode_key(pending):
            veh.heartbeat, veh.mode_pending = ev, None  # repeated: the vehicle changed
            return
        if pending is not None:
            veh.unconfirmed_modes += 1  # the change before was not repeated
        if believed is None or key == _mode_key(believed):
            veh.heartbeat, veh.mode_pending = ev, None
        else:
            veh.mode_pending = ev

    def off_route(self, event: Heartbeat) -> None:
        """A heartbeat claiming ``event.sysid`` came from a sender that is not its route: not
        believed, counted (``off_route``) once the sysid is known."""
        veh = self._vehicles.get(event.sysid)
        if veh is not None:
            veh.off_route += 1

    def _on_position(self, veh: _Vehicle, ev: LocalPositionNed) -> None:
        if self._replaces(veh, veh.position, ev) and self._reachable(veh, ev):
            veh.position = ev
            offset, _ = veh.boot_offset(self._floors_s[0])
            if offset is not None:  # this measurement's one-way downlink delay
                veh.downlink.append(ev.rx_time_s - (offset + ev.time_boot_ms * 1e-3))

    def _reachable(self, veh: _Vehicle, ev: LocalPositionNed) -> bool:
        """The reachability gate (module notes (e)): whether ``ev`` may follow the track."""
        old = veh.position
        if old is None or _plausible(old, ev, self.config):
            veh.position_run.clear()
            return True
        veh.implausible += 1
        veh.implausible_rx_s = ev.rx_time_s
        run = veh.position_run
        if run and not _plausible(run[-1], ev, self.config):
            run.clear()
        run.append(ev)
        if len(run) < self.config.confirm_samples:
            return False
        run.clear()  # a new, self-consistent track and nothing of the old one: an EKF reset
        veh.track_resets += 1
        return True

    def _on_attitude(self, veh: _Vehicle, ev: Attitude) -> None:
        if self._replaces(veh, veh.attitude, ev):
            veh.attitude = ev

    def _on_global(self, veh: _Vehicle, ev: GlobalPositionInt) -> None:
        if self._replaces(veh, veh.global_pos, ev):
            veh.global_pos = ev

    def _on_home(self, veh: _Vehicle, ev: HomePosition) -> None:
        veh.home = ev

    def _on_origin(self, veh: _Vehicle, ev: GpsGlobalOrigin) -> None:
        veh.origin = ev

    def _on_sys_status(self, veh: _Vehicle, ev: SysStatus) -> None:
        veh.sys_status = ev

    def _on_ext_state(self, veh: _Vehicle, ev: ExtendedSysState) -> None:
        veh.ext_state = ev

    def _on_battery(self, veh: _Vehicle, ev: BatteryStatus) -> None:
        veh.battery = ev

    def _on_ack(self, veh: _Vehicle, ev: CommandAck) -> None:
        acks = veh.ack.get(ev.command)
        if acks is None:
            acks = veh.ack[ev.command] = deque(maxlen=_ACKS_KEPT)
        acks.append(ev)

    def _on_param(self, veh: _Vehicle, ev: ParamValue) -> None:
        veh.params[ev.param_id] = ev

    def _on_statustext(self, veh: _Vehicle, ev: StatusText) -> None:
        veh.status_texts.append(ev)

    def _on_system_time(self, veh: _Vehicle, ev: SystemTime) -> None:
        old = veh.system_time
        if not self._newer(veh, None if old is None else old.time_boot_ms, ev.time_boot_ms):
            return
        veh.system_time = ev
        boot_s = ev.time_boot_ms * 1e-3
        rtt = _median(veh.rtt)
        if self.config.shared_clock and ev.time_unix_usec and rtt is not None:
            unix_s = ev.time_unix_usec * 1e-6
            one_way = ev.rx_time_s - unix_s
            tol = self.config.unix_agree_tol_s
            # the newest round trip too: a link that just got slower is not a foreign clock
            bound = max(rtt, veh.rtt_last or 0.0)
            if -tol <= one_way <= bound + tol:
                # exact (both stamps are the vehicle's): keep only the newest, so a boot
                # clock that slips against Unix time (a SITL slowed down under load) is
                # followed within one SYSTEM_TIME period rather than half a median window
                veh.unix_offset = unix_s - boot_s
                veh.unix_disagree_run = 0
                return
            veh.unix_disagree += 1  # this sample is not used, whatever came before
            veh.unix_disagree_run += 1
            if veh.unix_disagree_run >= _UNIX_DISAGREE_VOIDS:
                veh.unix_offset = None  # a Unix time that keeps disagreeing is not ours
            if veh.unix_offset is not None:
                return
        up_floor, down_floor = self._floors_s
        down_max = down_floor if rtt is None else max(down_floor, rtt - up_floor)
        veh.rx_offsets.append(ev.rx_time_s - boot_s - down_max)

    def _on_timesync(self, veh: _Vehicle, ev: Timesync) -> None:
        if ev.is_request:
            return  # the peer asks us; answering is the service's job
        replied = self._pending_timesync.get(ev.ts1)
        if replied is None or ev.sysid in replied:
            veh.timesync_unmatched += 1
            return
        replied.add(ev.sysid)
        t_send = ev.ts1 * 1e-9
        rtt = ev.rx_time_s - t_send
        if not 0.0 <= rtt <= self.config.max_rtt_s:
            veh.timesync_unmatched += 1
            return
        veh.rtt.append(rtt)
        veh.rtt_last = rtt
        tc1_s = ev.tc1 * 1e-9
        if 0.0 < tc1_s < _UNIX_EPOCH_2001_S:  # a boot-based clock (PX4, ArduPilot)
            sample = (t_send, ev.rx_time_s, tc1_s)
            tol = self.config.clock_slip_tol_s
            watch = veh.unix_offset is None
            if veh.timesync.add(sample, self._floors_s, tol, watch=watch):
                # the samples measured with the old mapping are wrong by the slip
                veh.downlink.clear()
                veh.uplink.clear()
                veh.ahead_run.clear()

    def _on_target(self, veh: _Vehicle, ev: PositionTargetLocalNed) -> None:
        if not veh.markers:
            return
        offset, _ = veh.boot_offset(self._floors_s[0])
        if offset is None:
            return
        t_echo = offset + ev.time_boot_ms * 1e-3
        key = (ev.pos_ned_m, ev.vel_ned_m_s, ev.acc_ned_m_s2)
        markers = veh.markers
        for i in range(len(markers) - 1, -1, -1):
            t_send, mkey = markers[i]
            if t_send <= t_echo and all(_close(a, b) for a, b in zip(mkey, key, strict=True)):
                veh.uplink.append(t_echo - t_send)
                veh.uplink_samples += 1
                for _ in range(i + 1):  # this marker and every older one are done
                    markers.popleft()
                return

    # ----------------------------------------------------------------- output
    def sysids(self) -> list[int]:
        """System ids of the vehicles seen, in order of appearance."""
        return list(self._vehicles)

    def other_gcs(self) -> Mapping[int, float]:
        """Other ground stations heard (sysid -> last heartbeat receive time)."""
        return MappingProxyType(dict(self._other_gcs))

    def reboots(self, sysid: int) -> int:
        """Restarts of ``sysid`` seen so far (its boot time went back); 0 if never heard."""
        veh = self._vehicles.get(sysid)
        return 0 if veh is None else veh.reboots

    def last_ack(
        self, sysid: int, command: int, *, to: tuple[int, int] | None = None
    ) -> CommandAck | None:
        """The newest COMMAND_ACK of ``command`` from ``sysid``; with ``to`` (our sysid,
        compid), the newest one addressed to us: its target_system/target_component are
        ours, or 0 (a sender that does not fill them, MAVLink 1). An ACK to another ground
        station's command is then never taken for ours."""
        veh = self._vehicles.get(sysid)
        acks = None if veh is None else veh.ack.get(command)
        if not acks:
            return None
        if to is None:
            return acks[-1]
        for ack in reversed(acks):
            target = (ack.target_system, ack.target_component)
            if target == to or ack.target_system == 0:
                return ack
        return None

    def vehicles(self) -> list[int]:
        """Sysids that sent an autopilot HEARTBEAT (vehicles, not other ground stations nor
        senders of other frames only)."""
        return [s for s, v in self._vehicles.items() if v.heartbeat is not None]

    def forget(self, sysid: int) -> None:
        """Drop everything known of ``sysid`` (it is new when heard again)."""
        self._vehicles.pop(sysid, None)

    def implausible(self, sysid: int) -> int:
        """Reports of ``sysid`` rejected as impossible so far: outside the reachability gate or
        stamped after their reception (module notes (d), (e)); 0 for an unknown sysid."""
        veh = self._vehicles.get(sysid)
        return 0 if veh is None else veh.implausible + veh.clock_ahead

    def param(self, sysid: int, name: str) -> ParamValue | None:
        """The newest PARAM_VALUE of parameter ``name`` from ``sysid``."""
        veh = self._vehicles.get(sysid)
        return None if veh is None else veh.params.get(name)

    def latest_position(self, sysid: int) -> LocalPositionNed | None:
        """The newest LOCAL_POSITION_NED event of ``sysid`` (by vehicle time)."""
        veh = self._vehicles.get(sysid)
        return None if veh is None else veh.position

    def latest_global(self, sysid: int) -> GlobalPositionInt | None:
        """The newest GLOBAL_POSITION_INT event of ``sysid`` (by vehicle time)."""
        veh = self._vehicles.get(sysid)
        return None if veh is None else veh.global_pos

    def origin(self, sysid: int) -> VehicleOrigin | None:
        """Where ``sysid``'s local NED frame is anchored: its GPS_GLOBAL_ORIGIN, else the origin
        its HOME_POSITION implies (home's WGS84 position and its local position); None while
        it has sent neither (:mod:`gcs.link.world`)."""
        veh = self._vehicles.get(sysid)
        if veh is None:
            return None
        if veh.origin is not None:
            o = veh.origin
            home = Home(lat_deg=o.lat_deg, lon_deg=o.lon_deg, alt_m=o.alt_amsl_m)
            return VehicleOrigin(sysid=sysid, origin=home, source="gps_global_origin")
        if veh.home is not None:
            h = veh.home
            home = Home(lat_deg=h.lat_deg, lon_deg=h.lon_deg, alt_m=h.alt_amsl_m)
            return VehicleOrigin.from_home_position(sysid, home, h.pos_ned_m)
        return None

    def to_our_clock(self, sysid: int, time_boot_ms: int) -> float | None:
        """Map a vehicle boot time to our clock (Unix s); None without an offset yet."""
        veh = self._vehicles.get(sysid)
        if veh is None:
            return None
        offset, _ = veh.boot_offset(self._floors_s[0])
        return None if offset is None else offset + time_boot_ms * 1e-3

    def snapshot(self, sysid: int, now_s: float) -> VehicleSnapshot:
        """The frozen view of one vehicle at ``now_s``; KeyError if never seen."""
        veh = self._vehicles[sysid]
        hb, pend = veh.heartbeat, veh.mode_pending
        pos = veh.position
        att = veh.attitude
        offset, source = veh.boot_offset(self._floors_s[0])
        state_time = None if pos is None or offset is None else offset + pos.time_boot_ms * 1e-3
        last_hb = veh.last_heartbeat_rx_s
        stale = last_hb is None or now_s - last_hb > self.config.stale_after_s
        win = self.config.rate_window_s
        rates = {}
        for name, (start, count, rate) in veh.rates.items():
            elapsed = now_s - start
            rates[name] = rate if elapsed < 2 * win else count / elapsed
        received = sum(s[1] for s in veh.seq.values())
        counters = LinkCounters(
            received=received,
            lost=sum(s[2] for s in veh.seq.values()),
            reordered=sum(s[3] for s in veh.seq.values()),
            duplicates=veh.duplicates,
            ignored_old=veh.ignored_old,
            reboots=veh.reboots,
            timesync_unmatched=veh.timesync_unmatched,
            uplink_samples=veh.uplink_samples,
            unix_disagree=veh.unix_disagree,
            implausible=veh.implausible,
            track_resets=veh.track_resets,
            unconfirmed_reboots=veh.unconfirmed_reboots,
            unconfirmed_modes=veh.unconfirmed_modes,
            off_route=veh.off_route,
            clock_ahead=veh.clock_ahead,
            clock_restarts=veh.clock_restarts,
            clock_slips=veh.timesync.slips,
        )
        return VehicleSnapshot(
            sysid=sysid,
            now_s=now_s,
            mav_type=None if hb is None else hb.mav_type,
            autopilot=None if hb is None else hb.autopilot,
            base_mode=None if hb is None else hb.base_mode,
            custom_mode=None if hb is None else hb.custom_mode,
            mode_name=None if hb is None else hb.mode_name,
            armed=False if hb is None else hb.armed,
            system_status=None if hb is None else hb.system_status,
            last_heartbeat_rx_s=last_hb,
            stale=stale,
            mode_rx_s=None if hb is None else hb.rx_time_s,
            pending_mode_name=None if pend is None else pend.mode_name,
            pending_armed=pend is not None and pend.armed,
            pending_rx_s=None if pend is None else pend.rx_time_s,
            pos_ned_m=None if pos is None else _readonly(pos.pos_ned_m),
            vel_ned_m_s=None if pos is None else _readonly(pos.vel_ned_m_s),
            state_time_boot_ms=None if pos is None else pos.time_boot_ms,
            state_rx_time_s=None if pos is None else pos.rx_time_s,
            state_time_s=state_time,
            state_age_s=None if state_time is None else now_s - state_time,
            rpy_rad=None if att is None else _readonly(att.rpy_rad),
            attitude_time_boot_ms=None if att is None else att.time_boot_ms,
            landed_state=None if veh.ext_state is None else veh.ext_state.landed_state,
            boot_offset_s=offset,
            boot_offset_source=source,
            rtt_s=_median(veh.rtt),
            rtt_last_s=veh.rtt_last,
            downlink_delay_s=_median(veh.downlink),
            uplink_delay_s=_median(veh.uplink),
            rates_hz=MappingProxyType(rates),
            counters=counters,
            spoof_suspected=veh.implausible_rx_s is not None
            and now_s - veh.implausible_rx_s <= SPOOF_FLAG_S,
        )

    def snapshots(self, now_s: float) -> tuple[VehicleSnapshot, ...]:
        """:meth:`snapshot` of every vehicle, by sysid."""
        return tuple(self.snapshot(s, now_s) for s in sorted(self._vehicles))
