"""ADS-B traffic (ADSB_VEHICLE) as intruders: decoded into the controlled vehicle's LOCAL_NED.

ArduPilot and PX4 forward the traffic their ADS-B receiver hears as
ADSB_VEHICLE (#246), one message per aircraft, from the vehicle's own system
id. The codec already turns a message into :class:`gcs.link.events.AdsbVehicle`
in SI units; this module (sans-I/O, no clock: times are arguments) turns it
into an intruder track:

* position: lat/lon/altitude relative to the controlled vehicle's home,
  through the one flat-earth conversion of :func:`gcs.geo.global_to_ned`
  (``n = dlat R``, ``e = dlon R cos lat0``, ``d = alt0 - alt``), plus the
  home's own LOCAL_NED position from HOME_POSITION (PX4's local origin need
  not be home). ``altitude_type`` PRESSURE_QNH (0) is taken as AMSL (a QNH
  barometric altitude is referenced to mean sea level); GEOMETRIC (1) is the
  WGS84 ellipsoid height, AMSL = h - N with the geoid undulation N of
  :class:`AdsbConfig` (MAVLink ADSB_ALTITUDE_TYPE);
* velocity: ``heading`` is the course over ground clockwise from north, so
  ``v_n = v_h cos(hdg)``, ``v_e = v_h sin(hdg)``; ``ver_velocity`` is positive
  up, so ``v_d = -v_v`` (MAVLink ADSB_VEHICLE field descriptions);
* time: ``tslc`` is the time since the receiver last heard the aircraft, whole
  seconds. The report left the vehicle ``downlink_delay_s`` before we received
  it, so the position is from ``t_meas = rx_time - downlink_delay - tslc``
  (our clock), and its age at reception is ``downlink_delay + tslc``;
* validity from ``flags`` (ADSB_FLAGS): no VALID_COORDS or no VALID_ALTITUDE
  -> rejected (no 3-D position); the horizontal velocity needs VALID_HEADING
  and VALID_VELOCITY, the vertical one VERTICAL_VELOCITY_VALID or
  VALID_VELOCITY (senders that predate the vertical flag set only the latter);
  a track without a velocity is kept (for display) but gives no state, so no
  delayed-state prediction is built from guessed values;
* identity: the 24-bit ICAO address. :func:`intruder_key` maps it to an
  integer key above every MAVLink system id (1..255), so an ADS-B intruder and
  a telemetry intruder never share a predictor.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home, global_to_ned
from gcs.link.events import AdsbVehicle

ADSB_KEY_BASE = 1 << 24
"""Intruder keys of ADS-B traffic are ``ADSB_KEY_BASE + icao_address`` (> any sysid)."""

ICAO_MAX = (1 << 24) - 1
"""Largest 24-bit ICAO address."""

FLAG_COORDS = mavlink2.ADSB_FLAGS_VALID_COORDS
FLAG_ALTITUDE = mavlink2.ADSB_FLAGS_VALID_ALTITUDE
FLAG_HEADING = mavlink2.ADSB_FLAGS_VALID_HEADING
FLAG_VELOCITY = mavlink2.ADSB_FLAGS_VALID_VELOCITY
FLAG_VERTICAL_VELOCITY = mavlink2.ADSB_FLAGS_VERTICAL_VELOCITY_VALID
FLAG_CALLSIGN = mavlink2.ADSB_FLAGS_VALID_CALLSIGN
FLAG_SIMULATED = mavlink2.ADSB_FLAGS_SIMULATED

ALTITUDE_QNH = mavlink2.ADSB_ALTITUDE_TYPE_PRESSURE_QNH
ALTITUDE_GEOMETRIC = mavlink2.ADSB_ALTITUDE_TYPE_GEOMETRIC


class AdsbRejected(ValueError):
    """An ADSB_VEHICLE that gives no usable track; ``reason`` is a short counter key."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def intruder_key(icao_address: int) -> int:
    """The intruder key of an ICAO address: ``ADSB_KEY_BASE + icao`` (never a MAVLink sysid)."""
    if not 0 <= icao_address <= ICAO_MAX:
        raise ValueError(f"ICAO address must be 24-bit, got {icao_address}")
    return ADSB_KEY_BASE + icao_address


def icao_of_key(key: int) -> int | None:
    """The ICAO address behind an intruder key, or None for a MAVLink sysid."""
    icao = key - ADSB_KEY_BASE
    return icao if 0 <= icao <= ICAO_MAX else None


def velocity_ned(
    heading_deg: float, hor_velocity_m_s: float, ver_velocity_up_m_s: float
) -> np.ndarray:
    """NED velocity (shape (3,), m/s) from course over ground, ground speed and climb rate.

    ``v = [v_h cos(hdg), v_h sin(hdg), -v_v]``, heading clockwise from north,
    climb positive up (MAVLink ADSB_VEHICLE).
    """
    hdg = math.radians(heading_deg)
    return np.array(
        [hor_velocity_m_s * math.cos(hdg), hor_velocity_m_s * math.sin(hdg), -ver_velocity_up_m_s]
    )


@dataclass(frozen=True, kw_only=True)
class AdsbConfig:
    """How ADS-B traffic is accepted.

    Attributes
    ----------
    max_age_s : float
        Tracks older than this (at ``now``) are dropped, s.
    geoid_undulation_m : float
        Geoid height above the WGS84 ellipsoid at home, m, for GEOMETRIC
        altitudes (AMSL = h - N); 0 treats both altitude types as AMSL.
    ignore_icao : frozenset of int
        ICAO addresses never taken as intruders (our own transponder).
    """

    max_age_s: float = 10.0
    geoid_undulation_m: float = 0.0
    ignore_icao: frozenset[int] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_age_s) and self.max_age_s > 0):
            raise ValueError(f"AdsbConfig.max_age_s must be > 0, got {self.max_age_s!r}")
        if not math.isfinite(self.geoid_undulation_m):
            raise ValueError("AdsbConfig.geoid_undulation_m must be finite")


@dataclass(frozen=True, kw_only=True)
class AdsbTrack:
    """One aircraft's newest ADS-B report in the controlled vehicle's LOCAL_NED.

    Attributes
    ----------
    icao_address : int
        24-bit ICAO address (the aircraft's identity).
    callsign : str
        Callsign ("" unless VALID_CALLSIGN).
    reporter_sysid : int
        MAVLink system that relayed it (the vehicle carrying the receiver).
    pos_ned_m : ndarray, shape (3,)
        Position at ``t_meas_s``, LOCAL_NED, m.
    vel_ned_m_s : ndarray, shape (3,), or None
        Velocity, NED m/s; None when ``flags`` do not vouch for it.
    t_meas_s : float
        Our-clock time of the position, ``rx_time - downlink_delay - tslc``, s.
    rx_time_s : float
        Our receive time, s.
    age_at_rx_s : float
        ``downlink_delay + tslc``, s.
    flags, emitter_type : int
        As received (ADSB_FLAGS, ADSB_EMITTER_TYPE).
    """

    icao_address: int
    callsign: str
    reporter_sysid: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray | None
    t_meas_s: float
    rx_time_s: float
    age_at_rx_s: float
    flags: int
    emitter_type: int

    def __post_init__(self) -> None:
        if np.shape(self.pos_ned_m) != (3,) or not np.all(np.isfinite(self.pos_ned_m)):
            raise ValueError("AdsbTrack.pos_ned_m must be 3 finite numbers")
        if self.vel_ned_m_s is not None and (
            np.shape(self.vel_ned_m_s) != (3,) or not np.all(np.isfinite(self.vel_ned_m_s))
        ):
            raise ValueError("AdsbTrack.vel_ned_m_s must be 3 finite numbers or None")
        if not 0 <= self.icao_address <= ICAO_MAX:
            raise ValueError(f"ICAO address must be 24-bit, got {self.icao_address}")

    @property
    def key(self) -> int:
        """Intruder key (:func:`intruder_key`)."""
        return intruder_key(self.icao_address)

    def age_s(self, now_s: float) -> float:
        """How old the position is at ``now_s`` (our clock), s."""
        return now_s - self.t_meas_s

    def state(self) -> np.ndarray | None:
        """``[pos_ned_m, vel_ned_m_s]``, shape (6,), or None without a valid velocity."""
        if self.vel_ned_m_s is None:
            return None
        return np.concatenate([self.pos_ned_m, self.vel_ned_m_s])


def decode_track(
    event: AdsbVehicle,
    home: Home,
    *,
    home_local_ned_m: np.ndarray | None = None,
    downlink_delay_s: float = 0.0,
    geoid_undulation_m: float = 0.0,
) -> AdsbTrack:
    """An ADSB_VEHICLE as a track in LOCAL_NED (module notes for the conversions).

    Parameters
    ----------
    event : AdsbVehicle
        The decoded message (SI units).
    home : Home
        The controlled vehicle's geodetic home (HOME_POSITION).
    home_local_ned_m : ndarray, shape (3,), optional
        Home's position in LOCAL_NED (HOME_POSITION x, y, z), m; default 0.
    downlink_delay_s : float
        The relaying vehicle's downlink delay estimate, s (>= 0).
    geoid_undulation_m : float
        N for GEOMETRIC altitudes, m.

    Raises
    ------
    AdsbRejected
        Without valid coordinates or altitude, or with an unknown altitude type.
    """
    flags = event.flags
    if not flags & FLAG_COORDS:
        raise AdsbRejected("no_coords", f"{event.icao_address:06X}: coordinates not valid")
    if not flags & FLAG_ALTITUDE:
        raise AdsbRejected("no_altitude", f"{event.icao_address:06X}: altitude not valid")
    if event.altitude_type == ALTITUDE_QNH:
        alt_amsl_m = event.altitude_m
    elif event.altitude_type == ALTITUDE_GEOMETRIC:
        alt_amsl_m = event.altitude_m - geoid_undulation_m
    else:
        raise AdsbRejected("altitude_type", f"unknown altitude_type {event.altitude_type}")
    if not (math.isfinite(downlink_delay_s) and downlink_delay_s >= 0):
        raise ValueError(f"downlink_delay_s must be >= 0, got {downlink_delay_s!r}")
    pos = global_to_ned(event.lat_deg, event.lon_deg, alt_amsl_m, home)
    if home_local_ned_m is not None:
        pos = pos + np.asarray(home_local_ned_m, dtype=float)
    hor_ok = bool(flags & FLAG_HEADING) and bool(flags & FLAG_VELOCITY)
    ver_ok = bool(flags & (FLAG_VERTICAL_VELOCITY | FLAG_VELOCITY))
    vel = (
        velocity_ned(event.heading_deg, event.hor_velocity_m_s, event.ver_velocity_m_s)
        if hor_ok and ver_ok
        else None
    )
    age = downlink_delay_s + float(event.tslc_s)
    return AdsbTrack(
        icao_address=event.icao_address,
        callsign=event.callsign if flags & FLAG_CALLSIGN else "",
        reporter_sysid=event.sysid,
        pos_ned_m=pos,
        vel_ned_m_s=vel,
        t_meas_s=event.rx_time_s - age,
        rx_time_s=event.rx_time_s,
        age_at_rx_s=age,
        flags=flags,
        emitter_type=event.emitter_type,
    )


def steps_for_age(age_s: float, dt_s: float) -> int:
    """Whole prediction steps that cover an age: ``ceil(age / dt)`` (ARCHITECTURE.md "Time")."""
    if not (math.isfinite(age_s) and age_s >= 0 and dt_s > 0):
        raise ValueError(f"need age_s >= 0 and dt_s > 0, got {age_s!r}, {dt_s!r}")
    return math.ceil(age_s / dt_s - 1e-9)


class AdsbTable:
    """The newest track per ICAO address (sans-I/O; times are arguments).

    Parameters
    ----------
    config : AdsbConfig, optional
    """

    def __init__(self, config: AdsbConfig | None = None) -> None:
        self.config = config if config is not None else AdsbConfig()
        self._tracks: dict[int, AdsbTrack] = {}
        self.counters: Counter[str] = Counter()
        """Reports by outcome: ``accepted``, ``older``, ``ignored`` and the rejection reasons."""

    def ingest(
        self,
        event: AdsbVehicle,
        home: Home,
        *,
        home_local_ned_m: np.ndarray | None = None,
        downlink_delay_s: float = 0.0,
    ) -> AdsbTrack | None:
        """Take one report; returns the new track, or None if it was not used (counted)."""
        if event.icao_address in self.config.ignore_icao:
            self.counters["ignored"] += 1
            return None
        try:
            track = decode_track(
                event,
                home,
                home_local_ned_m=home_local_ned_m,
                downlink_delay_s=downlink_delay_s,
                geoid_undulation_m=self.config.geoid_undulation_m,
            )
        except AdsbRejected as exc:
            self.counters[exc.reason] += 1
            return None
        old = self._tracks.get(track.icao_address)
        if old is not None and old.t_meas_s > track.t_meas_s:
            self.counters["older"] += 1
            return None
        self._tracks[track.icao_address] = track
        self.counters["accepted"] += 1
        return track

    def tracks(self, now_s: float) -> tuple[AdsbTrack, ...]:
        """Tracks no older than ``max_age_s`` at ``now_s``, by ICAO address; drops the rest."""
        for icao, t in list(self._tracks.items()):
            if t.age_s(now_s) > self.config.max_age_s:
                del self._tracks[icao]
                self.counters["expired"] += 1
        return tuple(self._tracks[i] for i in sorted(self._tracks))
