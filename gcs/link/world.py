"""One local NED frame per mission, and every vehicle's reports placed in it.

Each autopilot reports LOCAL_POSITION_NED about its own EKF origin, which it
announces in GPS_GLOBAL_ORIGIN (and implies in HOME_POSITION: home in WGS84 and in
its local frame). Two vehicles' local positions can only be compared in one frame:
the mission's, whose origin is the controlled vehicle's own origin (so its
measurements and setpoints need no conversion) or a configured one. A vehicle's
local position goes through WGS84 into the mission frame
(:func:`gcs.geo.change_origin`, error stated there); traffic that is global already
(ADS-B, GLOBAL_POSITION_INT) goes straight in (:meth:`MissionFrame.from_global`).
A vehicle whose origin is unknown cannot be placed, and is not planned against.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from gcs.geo import Home, change_origin, global_to_ned, origin_from_home

OriginSource = Literal["gps_global_origin", "home_position", "configured"]


@dataclass(frozen=True, kw_only=True)
class VehicleOrigin:
    """Where a vehicle's local NED frame is anchored, and how we know."""

    sysid: int
    origin: Home
    source: OriginSource

    @classmethod
    def from_home_position(
        cls, sysid: int, home: Home, home_pos_ned_m: tuple[float, float, float]
    ) -> VehicleOrigin:
        """From HOME_POSITION: home in WGS84 and its position in the local frame."""
        return cls(
            sysid=sysid,
            origin=origin_from_home(home, np.asarray(home_pos_ned_m, dtype=float)),
            source="home_position",
        )


@dataclass(frozen=True, kw_only=True)
class MissionFrame:
    """The local NED frame a mission plans, logs and shows in.

    ``owner`` is the vehicle whose own local frame this is (None for a configured
    origin): its positions and setpoints pass unchanged.
    """

    origin: Home
    source: OriginSource
    owner: int | None = None

    @classmethod
    def of_vehicle(cls, vehicle: VehicleOrigin) -> MissionFrame:
        """The frame of ``vehicle`` (the controlled vehicle's, by default)."""
        return cls(origin=vehicle.origin, source=vehicle.source, owner=vehicle.sysid)

    def from_vehicle(self, pos_ned_m: np.ndarray, vehicle: VehicleOrigin) -> np.ndarray:
        """A position of ``vehicle``'s local frame in this frame, m."""
        if vehicle.sysid == self.owner:
            return np.array(pos_ned_m, dtype=float)
        return change_origin(pos_ned_m, vehicle.origin, self.origin)

    def to_vehicle(self, pos_ned_m: np.ndarray, vehicle: VehicleOrigin) -> np.ndarray:
        """A position of this frame in ``vehicle``'s local frame (its setpoints), m."""
        if vehicle.sysid == self.owner:
            return np.array(pos_ned_m, dtype=float)
        return change_origin(pos_ned_m, self.origin, vehicle.origin)

    def from_global(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> np.ndarray:
        """A WGS84 position (deg, m AMSL) in this frame, m."""
        return global_to_ned(lat_deg, lon_deg, alt_amsl_m, self.origin)

    def as_json(self) -> dict[str, Any]:
        """What logs, ``/predictions`` and the viewer say about the frame they are in."""
        return {
            "frame": "LOCAL_NED",
            "origin": {
                "lat_deg": self.origin.lat_deg,
                "lon_deg": self.origin.lon_deg,
                "alt_amsl_m": self.origin.alt_m,
            },
            "source": self.source,
            "owner_sysid": self.owner,
        }
