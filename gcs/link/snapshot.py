"""What the tracker tells of one vehicle: :class:`VehicleSnapshot`, frozen at an instant, with
its loss and bookkeeping :class:`LinkCounters` (:mod:`gcs.link.tracker` makes them; its
module notes define every figure)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True, slots=True)
class LinkCounters:
    """Loss and bookkeeping counters of one vehicle."""

    received: int
    lost: int
    reordered: int
    duplicates: int
    ignored_old: int
    reboots: int
    timesync_unmatched: int
    uplink_samples: int
    unix_disagree: int = 0
    """SYSTEM_TIME Unix times that disagreed with our clock (not used, module notes (b))."""
    implausible: int = 0
    """Positions outside the reachable set of the track (rejected, module notes (e))."""
    track_resets: int = 0
    """Times a run of self-consistent rejected positions replaced the track (EKF reset)."""
    unconfirmed_reboots: int = 0
    """Samples of a clock that went back, not (yet) confirmed as a reboot."""
    unconfirmed_modes: int = 0
    """Heartbeats with a mode or armed state that the next one did not repeat (yet)."""
    off_route: int = 0
    """Heartbeats claiming this sysid from a sender other than its route (not believed)."""
    clock_ahead: int = 0
    """Reports stamped later than they were received (rejected, module notes (d))."""
    clock_restarts: int = 0
    """Times a run of such reports moved the clock mapping (module notes (d))."""
    clock_slips: int = 0
    """Times TIMESYNC replies proved the boot clock slipped and the mapping followed it
    (module notes (b) 2)."""

    @property
    def loss_ratio(self) -> float:
        """lost / (lost + received); 0 when nothing was received."""
        total = self.lost + self.received
        return self.lost / total if total else 0.0


@dataclass(frozen=True, kw_only=True)
class VehicleSnapshot:
    """What the GCS knows about one vehicle at ``now_s`` (immutable; arrays read-only).

    Times ``*_rx_time_s``, ``state_time_s`` and ``now_s`` are our clock (Unix
    s); ``*_time_boot_ms`` is the vehicle's clock. ``None`` means "not known
    yet" (no such message, or no clock offset to map a vehicle time).

    Attributes
    ----------
    pos_ned_m, vel_ned_m_s : ndarray, shape (3,), or None
        Newest LOCAL_POSITION_NED (m, m/s, MAV_FRAME_LOCAL_NED).
    state_time_s : float or None
        Our-clock time of that measurement, ``boot_offset_s + time_boot_ms / 1e3``.
    state_age_s : float or None
        ``now_s - state_time_s``: how old the measurement is.
    rpy_rad : ndarray, shape (3,), or None
        Newest ATTITUDE roll, pitch, yaw (rad).
    rtt_s, downlink_delay_s, uplink_delay_s : float or None
        Median estimates (s), see the module docstring; ``rtt_last_s`` the newest.
    rates_hz : mapping of message name to Hz
    """

    sysid: int
    now_s: float
    mav_type: int | None
    autopilot: int | None
    base_mode: int | None
    custom_mode: int | None
    mode_name: str | None
    armed: bool
    system_status: int | None
    last_heartbeat_rx_s: float | None
    stale: bool
    mode_rx_s: float | None
    """Receive time of the newest heartbeat that showed the believed mode and armed state
    (older than ``last_heartbeat_rx_s`` while a change waits for its repeat)."""
    pending_mode_name: str | None = None
    """The mode of a heartbeat that changed the mode or armed state, not repeated yet."""
    pending_armed: bool = False
    pending_rx_s: float | None = None
    """When that heartbeat was received (None: no change waiting)."""
    pos_ned_m: np.ndarray | None
    vel_ned_m_s: np.ndarray | None
    state_time_boot_ms: int | None
    state_rx_time_s: float | None
    state_time_s: float | None
    state_age_s: float | None
    rpy_rad: np.ndarray | None
    attitude_time_boot_ms: int | None
    landed_state: int | None
    boot_offset_s: float | None
    boot_offset_source: str | None
    rtt_s: float | None
    rtt_last_s: float | None
    downlink_delay_s: float | None
    uplink_delay_s: float | None
    rates_hz: Mapping[str, float]
    counters: LinkCounters
    spoof_suspected: bool = False
    """A report was rejected as impossible (the reachability gate, or a stamp later than its
    reception) within :data:`gcs.link.tracker.SPOOF_FLAG_S`."""

    def __post_init__(self) -> None:
        for name in ("pos_ned_m", "vel_ned_m_s", "rpy_rad"):
            v = getattr(self, name)
            if v is not None and v.shape != (3,):
                raise ValueError(f"{name} must have shape (3,), got {v.shape}")
