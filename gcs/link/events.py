"""Typed, frozen telemetry events decoded from MAVLink, and the flight-mode tables.

Every event is a keyword-only frozen dataclass that validates its values when
it is built (h11 style): the codec turns a ``ValueError`` raised here into a
counted rejection, so no NaN position, out-of-range latitude or impossible
system id ever reaches the tracker. Values are converted to SI units at this
boundary (``degE7 -> deg``, ``cm/s -> m/s``, ``mm -> m``) and carry the unit in
their name; vectors are tuples of floats, so that events stay immutable
(:class:`gcs.link.tracker.VehicleSnapshot` turns them into read-only arrays).

Common fields
-------------
sysid, compid : int
    MAVLink source system (1..255) and component (0..255) from the frame header.
seq : int
    The 8-bit frame sequence number (0..255), used by the tracker for loss.
rx_time_s : float
    Our receive time of the datagram (Unix seconds), an argument of the codec.

Messages with a vehicle clock carry it raw (``time_boot_ms``, ``time_usec``)
so that reordering is detected by exact integer comparison; those stamped with
``time_boot_ms`` first are :class:`BootTimedEvent`, whose ``time_boot_s`` gives it in
seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

Vec3 = tuple[float, float, float]


def _check_vec(name: str, value: tuple[float, ...], n: int) -> None:
    if len(value) != n:
        raise ValueError(f"{name} must have {n} components, got {len(value)}")
    # one test per vector: NaN and inf propagate through a sum (inf - inf is NaN), and
    # wire values are float32, so a finite vector cannot overflow the float64 sum
    if not math.isfinite(sum(value)):
        raise ValueError(f"{name} contains NaN or infinity: {value}")


def _check_range(name: str, value: int, lo: int, hi: int) -> None:
    if not lo <= value <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {value}")


def _check_lat_lon(lat_deg: float, lon_deg: float) -> None:
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"lat/lon out of range: {lat_deg}, {lon_deg}")


@dataclass(frozen=True, kw_only=True, slots=True)
class TelemetryEvent:
    """Base of every decoded message (see the module docstring for the fields)."""

    sysid: int
    compid: int
    seq: int
    rx_time_s: float

    def __post_init__(self) -> None:
        _check_range("sysid", self.sysid, 1, 255)
        _check_range("compid", self.compid, 0, 255)
        _check_range("seq", self.seq, 0, 255)
        if not math.isfinite(self.rx_time_s):
            raise ValueError(f"rx_time_s must be finite, got {self.rx_time_s}")


@dataclass(frozen=True, kw_only=True, slots=True)
class BootTimedEvent(TelemetryEvent):
    """An event stamped with the vehicle's time since boot, ``time_boot_ms`` (ms)."""

    time_boot_ms: int

    @property
    def time_boot_s(self) -> float:
        """Vehicle time since boot (s)."""
        return self.time_boot_ms * 1e-3


@dataclass(frozen=True, kw_only=True, slots=True)
class Heartbeat(TelemetryEvent):
    """HEARTBEAT (#0): vehicle type, autopilot, mode and armed state."""

    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    mavlink_version: int

    @property
    def armed(self) -> bool:
        """``MAV_MODE_FLAG_SAFETY_ARMED`` (128) in ``base_mode``."""
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def is_gcs(self) -> bool:
        """True for another ground station (``MAV_TYPE_GCS``), not a vehicle."""
        return self.mav_type == mavlink2.MAV_TYPE_GCS

    @property
    def mode_name(self) -> str:
        """The decoded flight mode, see :func:`decode_mode`."""
        return decode_mode(self.autopilot, self.mav_type, self.base_mode, self.custom_mode)


@dataclass(frozen=True, kw_only=True, slots=True)
class LocalPositionNed(BootTimedEvent):
    """LOCAL_POSITION_NED (#32): position (m) and velocity (m/s) in MAV_FRAME_LOCAL_NED."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        _check_vec("pos_ned_m", self.pos_ned_m, 3)
        _check_vec("vel_ned_m_s", self.vel_ned_m_s, 3)


@dataclass(frozen=True, kw_only=True, slots=True)
class Attitude(BootTimedEvent):
    """ATTITUDE (#30): roll, pitch, yaw (rad) and body rates FRD (rad/s)."""

    rpy_rad: Vec3
    rates_frd_rad_s: Vec3

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        _check_vec("rpy_rad", self.rpy_rad, 3)
        _check_vec("rates_frd_rad_s", self.rates_frd_rad_s, 3)


@dataclass(frozen=True, kw_only=True, slots=True)
class GlobalPositionInt(BootTimedEvent):
    """GLOBAL_POSITION_INT (#33) in degrees, metres and m/s; ``hdg_deg`` None if unknown."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    vel_ned_m_s: Vec3
    hdg_deg: float | None

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        _check_lat_lon(self.lat_deg, self.lon_deg)
        _check_vec("vel_ned_m_s", self.vel_ned_m_s, 3)


@dataclass(frozen=True, kw_only=True, slots=True)
class HomePosition(TelemetryEvent):
    """HOME_POSITION (#242): home in WGS84 (deg, m AMSL) and in the local NED frame (m)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    pos_ned_m: Vec3
    q: tuple[float, float, float, float]
    time_usec: int

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        _check_lat_lon(self.lat_deg, self.lon_deg)
        _check_vec("pos_ned_m", self.pos_ned_m, 3)


@dataclass(frozen=True, kw_only=True, slots=True)
class GpsGlobalOrigin(TelemetryEvent):
    """GPS_GLOBAL_ORIGIN (#49): the WGS84 origin (deg, m AMSL) of the vehicle's local NED frame
    (its EKF origin); ``time_usec`` 0 when not sent."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    time_usec: int

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        _check_lat_lon(self.lat_deg, self.lon_deg)


@dataclass(frozen=True, kw_only=True, slots=True)
class SysStatus(TelemetryEvent):
    """SYS_STATUS (#1): sensor bitmaps, load and the battery summary (None = not sent)."""

    sensors_present: int
    sensors_enabled: int
    sensors_health: int
    load_pct: float
    voltage_battery_v: float | None
    current_battery_a: float | None
    battery_remaining_pct: int | None
    drop_rate_comm_pct: float
    errors_comm: int


@dataclass(frozen=True, kw_only=True, slots=True)
class ExtendedSysState(TelemetryEvent):
    """EXTENDED_SYS_STATE (#245): ``MAV_VTOL_STATE`` and ``MAV_LANDED_STATE``."""

    vtol_state: int
    landed_state: int


@dataclass(frozen=True, kw_only=True, slots=True)
class PositionTargetLocalNed(BootTimedEvent):
    """POSITION_TARGET_LOCAL_NED (#85): the setpoint the vehicle is applying (its echo).

    A group (position, velocity, acceleration) is None when all three of its
    ignore bits are set in ``type_mask``; ignored single components read 0.0.
    """

    coordinate_frame: int
    type_mask: int
    pos_ned_m: Vec3 | None
    vel_ned_m_s: Vec3 | None
    acc_ned_m_s2: Vec3 | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            v = getattr(self, name)
            if v is not None:
                _check_vec(name, v, 3)
        for name in ("yaw_rad", "yaw_rate_rad_s"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{name} is not finite: {v}")


@dataclass(frozen=True, kw_only=True, slots=True)
class SystemTime(TelemetryEvent):
    """SYSTEM_TIME (#2): the vehicle's Unix time (µs, 0 = unknown) and its boot time (ms)."""

    time_unix_usec: int
    time_boot_ms: int


@dataclass(frozen=True, kw_only=True, slots=True)
class Timesync(TelemetryEvent):
    """TIMESYNC (#111): ``tc1 == 0`` is a request, otherwise a reply echoing ``ts1`` (ns)."""

    tc1: int
    ts1: int

    @property
    def is_request(self) -> bool:
        """True if this is the peer asking us (tc1 = 0)."""
        return self.tc1 == 0


@dataclass(frozen=True, kw_only=True, slots=True)
class CommandAck(TelemetryEvent):
    """COMMAND_ACK (#77): ``MAV_RESULT`` of a command we (or someone) sent."""

    command: int
    result: int
    progress: int
    result_param2: int
    target_system: int
    target_component: int


@dataclass(frozen=True, kw_only=True, slots=True)
class ParamValue(TelemetryEvent):
    """PARAM_VALUE (#22).

    ``param_value`` may legitimately be non-finite: PX4 sends integer
    parameters bit-cast into the float field.
    """

    param_id: str
    param_value: float
    param_type: int
    param_count: int
    param_index: int


@dataclass(frozen=True, kw_only=True, slots=True)
class AdsbVehicle(TelemetryEvent):
    """ADSB_VEHICLE (#246): a manned/unmanned aircraft seen by ADS-B, in SI units."""

    icao_address: int
    lat_deg: float
    lon_deg: float
    altitude_type: int
    altitude_m: float
    heading_deg: float
    hor_velocity_m_s: float
    ver_velocity_m_s: float
    callsign: str
    emitter_type: int
    tslc_s: int
    flags: int
    squawk: int

    def __post_init__(self) -> None:
        TelemetryEvent.__post_init__(self)
        _check_lat_lon(self.lat_deg, self.lon_deg)


@dataclass(frozen=True, kw_only=True, slots=True)
class BatteryStatus(TelemetryEvent):
    """BATTERY_STATUS (#147); None where the message says "not sent"."""

    battery_id: int
    battery_function: int
    battery_type: int
    temperature_c: float | None
    cell_voltages_v: tuple[float, ...]
    current_battery_a: float | None
    current_consumed_mah: int | None
    energy_consumed_hj: int | None
    battery_remaining_pct: int | None


@dataclass(frozen=True, kw_only=True, slots=True)
class StatusText(TelemetryEvent):
    """STATUSTEXT (#253): ``MAV_SEVERITY`` and the text."""

    severity: int
    text: str


@dataclass(frozen=True, kw_only=True, slots=True)
class OtherMessage(TelemetryEvent):
    """A valid message of the common dialect that we do not model (fields as decoded)."""

    msgid: int
    msg_type: str
    fields: Mapping[str, Any]


@dataclass(frozen=True, kw_only=True, slots=True)
class Rejection:
    """A piece of input the codec dropped, with the reason it was dropped.

    Attributes
    ----------
    peer : str
        The source address (``host:port``) the bytes came from.
    reason : str
        One of :data:`REJECT_REASONS`.
    nbytes : int
        How many input bytes this rejection accounts for.
    sysid, msgid : int or None
        Known only when the frame header could be read.
    detail : str
        Human-readable detail (pymavlink's message or our validation error).
    """

    peer: str
    reason: str
    nbytes: int
    sysid: int | None = None
    msgid: int | None = None
    detail: str = ""

    def __post_init__(self) -> None:
        if self.reason not in REJECT_REASONS:
            raise ValueError(f"unknown rejection reason {self.reason!r}")
        if self.nbytes < 0:
            raise ValueError(f"nbytes must be >= 0, got {self.nbytes}")


#: Every reason the codec may give for dropping input.
REJECT_REASONS: frozenset[str] = frozenset(
    {
        "empty",  # zero-length datagram
        "bad_prefix",  # bytes that are not the start of a frame
        "truncated",  # a frame that the datagram ends before
        "bad_crc",
        "bad_signature",  # signed, but not with our key (or altered)
        "unsigned",  # signing on: a frame without a signature
        "replay",  # signing on: a valid signature whose timestamp does not grow
        "stale_timestamp",  # signing on: a new stream more than a minute behind our clock
        "bad_incompat_flags",
        "unknown_msgid",
        "decode_error",  # pymavlink could not unpack the payload
        "sysid_zero",
        "spoofed_own_sysid",  # a packet claiming our own (GCS) system id
        "invalid_value",  # NaN/inf state, latitude out of range ...
    }
)


# --------------------------------------------------------------------------- modes
# PX4: custom_mode = (main << 16) | (sub << 24) (PX4 src/modules/commander/px4_custom_mode.h).
PX4_MAIN_MODES: Mapping[int, str] = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
PX4_AUTO_SUB_MODES: Mapping[int, str] = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}
# ArduCopter: custom_mode is the mode number (ArduCopter/mode.h, enum class Mode::Number).
ARDUCOPTER_MODES: Mapping[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
}
_COPTER_TYPES = frozenset(
    {
        mavlink2.MAV_TYPE_QUADROTOR,
        mavlink2.MAV_TYPE_COAXIAL,
        mavlink2.MAV_TYPE_HELICOPTER,
        mavlink2.MAV_TYPE_HEXAROTOR,
        mavlink2.MAV_TYPE_OCTOROTOR,
        mavlink2.MAV_TYPE_TRICOPTER,
        mavlink2.MAV_TYPE_DODECAROTOR,
        mavlink2.MAV_TYPE_DECAROTOR,
    }
)


def decode_mode(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    """Name the flight mode of a HEARTBEAT.

    PX4 (``MAV_AUTOPILOT_PX4``): ``main = (custom_mode >> 16) & 0xFF``,
    ``sub = (custom_mode >> 24) & 0xFF``; AUTO modes are named ``AUTO.<SUB>``
    (e.g. OFFBOARD is 6 << 16 = 393216). ArduPilot copters
    (``MAV_AUTOPILOT_ARDUPILOTMEGA`` with a rotorcraft ``mav_type``):
    ``custom_mode`` is the ArduCopter mode number (GUIDED 4). Without
    ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` the mode is ``"BASE_<base_mode>"``;
    unknown numbers are ``"CUSTOM_<custom_mode>"``.
    """
    if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"BASE_{base_mode}"
    if autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        name = PX4_MAIN_MODES.get(main)
        if name is None:
            return f"CUSTOM_{custom_mode}"
        if main == 4 and sub in PX4_AUTO_SUB_MODES:
            return f"AUTO.{PX4_AUTO_SUB_MODES[sub]}"
        return name
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA and mav_type in _COPTER_TYPES:
        return ARDUCOPTER_MODES.get(custom_mode, f"CUSTOM_{custom_mode}")
    return f"CUSTOM_{custom_mode}"


def encode_mode(autopilot: int, name: str) -> tuple[int, int]:
    """The inverse of :func:`decode_mode`: ``(base_mode, custom_mode)`` for SET_MODE.

    ``base_mode`` is ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``; ArduPilot is assumed
    to be a copter. Raises ``ValueError`` for a name the firmware does not have.
    """
    flag = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    upper = name.upper()
    if autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        if upper.startswith("AUTO."):
            sub_name = upper.split(".", 1)[1]
            for sub, sname in PX4_AUTO_SUB_MODES.items():
                if sname == sub_name:
                    return flag, (4 << 16) | (sub << 24)
        for main, mname in PX4_MAIN_MODES.items():
            if mname == upper:
                return flag, main << 16
    elif autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        for num, cname in ARDUCOPTER_MODES.items():
            if cname == upper:
                return flag, num
    else:
        raise ValueError(f"no mode table for autopilot {autopilot}")
    raise ValueError(f"unknown mode {name!r} for autopilot {autopilot}")
