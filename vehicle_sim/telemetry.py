"""The telemetry half of the simulated vehicle's MAVLink endpoint: one message per stream.

:class:`TelemetryMessages` builds the pymavlink messages of the streams
(:data:`vehicle_sim.endpoint.DEFAULT_RATES_HZ`) from the autopilot's state;
:class:`vehicle_sim.endpoint.VehicleEndpoint` packs and schedules them.
:func:`home_position_message` builds HOME_POSITION from a home alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home, ned_to_global
from gcs.link.signing import SignatureVerifier
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.modes import encode_mode, mav_autopilot
from vehicle_sim.noise import uniform_in_ball
from vehicle_sim.params import ParamStore

if TYPE_CHECKING:
    from vehicle_sim.endpoint import EndpointConfig

M = mavlink2

# SET_POSITION_TARGET_LOCAL_NED type_mask ignore bits (POSITION_TARGET_TYPEMASK).
IGNORE_POS = 0b111
IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6
FORCE_SET = 1 << 9
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11

#: SYS_STATUS sensor bits reported present, enabled and healthy.
SENSOR_BITS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
"""AUTOPILOT_VERSION.capabilities (the mission protocol: :mod:`vehicle_sim.mission_protocol`)."""


def home_position_message(home: Home, time_usec: int = 0) -> Any:
    """HOME_POSITION of ``home``: the local NED origin, level, no approach vector.

    Parameters
    ----------
    home : gcs.geo.Home
        The geodetic origin of the local NED frame (deg, m AMSL).
    time_usec : int
        The message's timestamp, µs (0: none, the field's default).

    Returns
    -------
    pymavlink.dialects.v20.common.MAVLink_home_position_message
    """
    return M.MAVLink_home_position_message(
        round(home.lat_deg * 1e7),
        round(home.lon_deg * 1e7),
        round(home.alt_m * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        time_usec,
    )


def quat_to_euler(quat_wxyz: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a unit quaternion, ZYX (aerospace) convention.

    roll = atan2(2(w x + y z), 1 - 2(x^2 + y^2)), pitch = asin(2(w y - z x)),
    yaw = atan2(2(w z + x y), 1 - 2(y^2 + z^2)) (Diebel 2006, "Representing
    attitude", Eq. 290 for the 3-2-1 sequence).
    """
    w, x, y, z = (float(v) for v in quat_wxyz)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


_NEEDS_EKF = frozenset(
    {
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_HOME_POSITION,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    }
)
"""Messages an autopilot sends only once its EKF has a position (``SIM_EKF_DELAY_S``)."""
_LOCAL_FRAME = frozenset(
    {
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_HOME_POSITION,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    }
)
"""What a vehicle without a local frame does not send (``SIM_NO_LOCAL``)."""


class TelemetryMessages:
    """Stream messages of one simulated vehicle, built from its autopilot (a mixin of
    :class:`vehicle_sim.endpoint.VehicleEndpoint`, which sets these attributes)."""

    config: EndpointConfig
    autopilot: Autopilot
    params: ParamStore
    _rng: np.random.Generator
    _verifier: SignatureVerifier | None
    _builder_map: dict[int, Callable[[float], Any]]

    @property
    def bad_datagram_count(self) -> int:
        """Datagrams that were not MAVLink (SYS_STATUS communication errors)."""
        raise NotImplementedError

    def _builders(self) -> dict[int, Callable[[float], Any]]:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_global_origin,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
        }

    def _build(self, msg_id: int, now_unix_s: float) -> Any | None:
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id in _NEEDS_EKF and self.autopilot.time_s < self.params.get("SIM_EKF_DELAY_S"):
            return None  # no position yet, as an autopilot before its EKF has one
        if msg_id in _LOCAL_FRAME and self.params.get("SIM_NO_LOCAL") >= 1:
            return None  # a vehicle that reports only WGS84 positions
        builder = self._builder_map.get(msg_id)
        return None if builder is None else builder(now_unix_s)

    # --------------------------------------------------------------- messages

    def _time_boot_ms(self) -> int:
        return int(self.autopilot.time_s * 1000.0) & 0xFFFFFFFF

    def _time_ns(self) -> int:
        return max(1, int(self.autopilot.time_s * 1e9))

    def _reported_pos_ned_m(self) -> np.ndarray:
        """True position plus noise uniform in the ball of radius SIM_POS_NOISE (m)."""
        pos = np.asarray(self.autopilot.body.pos_ned_m, dtype=float)
        r = self.params.get("SIM_POS_NOISE")
        if r <= 0:
            return pos
        return pos + uniform_in_ball(self._rng, r, 1)[0]

    def encoded_mode(self) -> tuple[int, int]:
        """(base_mode, custom_mode) the HEARTBEAT reports now."""
        enc = encode_mode(self.config.kind, self.autopilot.mode, armed=self.autopilot.armed)
        return enc.base_mode, enc.custom_mode

    def _heartbeat(self, now_unix_s: float) -> Any:
        base, custom = self.encoded_mode()
        ap = self.autopilot
        if not ap.armed:
            status = M.MAV_STATE_STANDBY
        elif ap.failsafe is not None:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, mav_autopilot(self.config.kind), base, custom, status, 3
        )

    def _sys_status(self, now_unix_s: float) -> Any:
        pct = float(self.autopilot.battery_remaining_pct)
        # GEOFENCE healthy though absent, as ArduPilot reports "no breach"
        return M.MAVLink_sys_status_message(
            SENSOR_BITS,
            SENSOR_BITS,
            SENSOR_BITS | M.MAV_SYS_STATUS_GEOFENCE,
            100,
            _battery_mv(pct),
            -1,
            round(pct),
            0,
            min(self.bad_datagram_count, 0xFFFF),
            0,
            0,
            0,
            0,
        )

    def _system_time(self, now_unix_s: float) -> Any:
        return M.MAVLink_system_time_message(int(now_unix_s * 1e6), self._time_boot_ms())

    def _attitude(self, now_unix_s: float) -> Any:
        body = self.autopilot.body
        roll, pitch, yaw = quat_to_euler(body.quat_wxyz)
        p, q, r = (float(v) for v in body.rates_frd_rad_s)
        return M.MAVLink_attitude_message(self._time_boot_ms(), roll, pitch, yaw, p, q, r)

    def _attitude_quaternion(self, now_unix_s: float) -> Any:
        body = self.autopilot.body
        w, x, y, z = (float(v) for v in body.quat_wxyz)
        p, q, r = (float(v) for v in body.rates_frd_rad_s)
        return M.MAVLink_attitude_quaternion_message(
            self._time_boot_ms(), w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position(self, now_unix_s: float) -> Any:
        n, e, d = (float(v) for v in self._reported_pos_ned_m())
        vn, ve, vd = (float(v) for v in self.autopilot.body.vel_ned_m_s)
        return M.MAVLink_local_position_ned_message(self._time_boot_ms(), n, e, d, vn, ve, vd)

    def _global_position(self, now_unix_s: float) -> Any:
        pos = self._reported_pos_ned_m()
        lat, lon, alt = ned_to_global(pos, self.config.home)
        vel = np.asarray(self.autopilot.body.vel_ned_m_s, dtype=float)
        vx, vy, vz = (int(np.clip(round(v * 100), -32767, 32767)) for v in vel)
        hdg = round(math.degrees(float(self.autopilot.yaw_rad)) * 100) % 36000
        return M.MAVLink_global_position_int_message(
            self._time_boot_ms(),
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round(-float(pos[2]) * 1000),
            vx,
            vy,
            vz,
            hdg,
        )

    def _position_target(self, now_unix_s: float) -> Any:
        tgt = self.autopilot.current_target
        mask = 0
        vals: list[float] = []
        for vec, bits in (
            (tgt.pos_ned_m, IGNORE_POS),
            (tgt.vel_ned_m_s, IGNORE_VEL),
            (tgt.acc_ned_m_s2, IGNORE_ACC),
        ):
            if vec is None:
                mask |= bits
                vals += [0.0, 0.0, 0.0]
            else:
                vals += [float(v) for v in vec]
        yaw, yaw_rate = 0.0, 0.0
        if tgt.yaw_rad is None:
            mask |= IGNORE_YAW
        else:
            yaw = float(tgt.yaw_rad)
        if tgt.yaw_rate_rad_s is None:
            mask |= IGNORE_YAW_RATE
        else:
            yaw_rate = float(tgt.yaw_rate_rad_s)
        return M.MAVLink_position_target_local_ned_message(
            self._time_boot_ms(), M.MAV_FRAME_LOCAL_NED, mask, *vals, yaw, yaw_rate
        )

    def _battery_status(self, now_unix_s: float) -> Any:
        pct = float(self.autopilot.battery_remaining_pct)
        cells = [65535] * 10
        cells[0] = _battery_mv(pct)
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            cells,
            -1,
            -1,
            -1,
            round(pct),
            0,
            M.MAV_BATTERY_CHARGE_STATE_OK,
            [0, 0, 0, 0],
            0,
            0,
        )

    def _home_position(self, now_unix_s: float) -> Any:
        return home_position_message(self.config.home, int(self.autopilot.time_s * 1e6))

    def _gps_global_origin(self, now_unix_s: float) -> Any:
        # the local NED frame's origin is home (HOME_POSITION's x, y, z are 0)
        home = self.config.home
        return M.MAVLink_gps_global_origin_message(
            round(home.lat_deg * 1e7),
            round(home.lon_deg * 1e7),
            round(home.alt_m * 1000),
            int(self.autopilot.time_s * 1e6),
        )

    def _extended_sys_state(self, now_unix_s: float) -> Any:
        return M.MAVLink_extended_sys_state_message(
            M.MAV_VTOL_STATE_UNDEFINED, int(self.autopilot.landed_state)
        )

    def _autopilot_version(self) -> Any:
        if self.config.kind == "px4":
            sw = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0 official (PX4 encoding)
        else:
            sw = (4 << 24) | (5 << 16) | (0 << 8) | 255  # ArduCopter 4.5.0 official
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES,
            sw,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x5349_4D00 + self.config.sysid,
            [0] * 18,
        )

    # ---------------------------------------------------------------- packing


def _battery_mv(pct: float) -> int:
    """Pack voltage, mV, linear in charge: 4S LiPo from 14.0 V (0 %) to 16.8 V (100 %)."""
    return round((14.0 + 2.8 * max(0.0, min(100.0, pct)) / 100.0) * 1000)
