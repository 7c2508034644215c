"""Geodetic <-> local NED conversion, shared by the GCS and the simulator.

One flat-earth (local tangent plane) conversion about a geodetic origin, used
wherever a WGS84 position meets ``MAV_FRAME_LOCAL_NED``: the simulator's
GLOBAL_POSITION_INT and global setpoints (:mod:`vehicle_sim.endpoint`), and the
GCS's ADS-B traffic (:mod:`gcs.link.adsb`).

The approximation (Stevens & Lewis, *Aircraft Control and Simulation*, 3rd
ed., §1.6) on a sphere of radius R:

.. math::

    n = (\\varphi - \\varphi_0) R, \\quad
    e = (\\lambda - \\lambda_0) R \\cos\\varphi_0, \\quad
    d = h_0 - h

with latitude :math:`\\varphi`, longitude :math:`\\lambda` in radians and
altitudes AMSL in metres. Good to centimetres over the few hundred metres a
scenario spans (the error grows with the square of the distance over R).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EARTH_RADIUS_M = 6_371_008.8
"""Mean Earth radius (IUGG), m, for the flat-earth conversion."""


@dataclass(frozen=True, kw_only=True)
class Home:
    """Geodetic origin of the local NED frame.

    Defaults are PX4 SITL's default home (Zurich, 488 m AMSL).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0
    """Altitude above mean sea level, m."""

    def __post_init__(self) -> None:
        if not (-90 < self.lat_deg < 90 and -180 <= self.lon_deg <= 180):
            raise ValueError(f"home lat/lon out of range: {self.lat_deg}, {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError("home altitude must be finite")


def ned_to_global(pos_ned_m: np.ndarray, home: Home) -> tuple[float, float, float]:
    """Latitude, longitude (deg) and AMSL altitude (m) of a local NED position.

    ``lat = lat0 + n / R``, ``lon = lon0 + e / (R cos lat0)``, ``alt = alt0 - d``
    (module notes).

    Parameters
    ----------
    pos_ned_m : ndarray, shape (3,)
        Position north, east, down relative to home, m.
    home : Home
        The frame's geodetic origin.
    """
    n, e, d = (float(v) for v in pos_ned_m)
    lat0 = math.radians(home.lat_deg)
    lat = home.lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(lat0)))
    return lat, lon, home.alt_m - d


def global_to_ned(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> np.ndarray:
    """Inverse of :func:`ned_to_global`: NED position relative to ``home``, shape (3,), m.

    ``alt_m`` is AMSL; ``n = dlat R``, ``e = dlon R cos lat0``, ``d = alt0 - alt``.
    """
    lat0 = math.radians(home.lat_deg)
    n = math.radians(lat_deg - home.lat_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - home.lon_deg) * EARTH_RADIUS_M * math.cos(lat0)
    return np.array([n, e, home.alt_m - alt_m])


def change_origin(pos_ned_m: np.ndarray, from_origin: Home, to_origin: Home) -> np.ndarray:
    r"""A position in the local NED frame about ``from_origin``, in the one about ``to_origin``.

    Through WGS84: :func:`ned_to_global` about ``from_origin`` (what the vehicle that
    owns that frame does to report GLOBAL_POSITION_INT; ArduPilot and PX4 use this
    flat-earth map about their EKF origin), then :func:`global_to_ned` about
    ``to_origin``. The same origins give back the position exactly (no round trip).

    Error: both maps are exact in north and down and scale east by
    :math:`\cos\varphi_0` of their own origin, so a position with east coordinate
    :math:`e` in a frame whose origin lies :math:`D_n` north of ``to_origin`` lands
    within :math:`|e| \tan|\varphi| |D_n| / R` of where the target frame's own map
    would put it: 1.1 mm for a vehicle 10 m east of its origin, origins 1 km apart at
    35 deg, 4 cm for 500 m and 500 m at 47 deg. Velocities need no conversion: the
    north axes of two frames whose origins are :math:`D` apart differ by
    :math:`D \tan\varphi / R` rad (1.7e-3 rad at 10 km, 5 mm/s at 3 m/s).
    """
    if from_origin == to_origin:
        return np.array(pos_ned_m, dtype=float)
    lat, lon, alt = ned_to_global(np.asarray(pos_ned_m, dtype=float), from_origin)
    return global_to_ned(lat, lon, alt, to_origin)


def origin_from_home(home: Home, home_pos_ned_m: np.ndarray) -> Home:
    """The geodetic origin of a local frame in which ``home`` stands at ``home_pos_ned_m``
    (HOME_POSITION carries both): the point ``-home_pos_ned_m`` from home."""
    lat, lon, alt = ned_to_global(-np.asarray(home_pos_ned_m, dtype=float), home)
    return Home(lat_deg=lat, lon_deg=lon, alt_m=alt)
