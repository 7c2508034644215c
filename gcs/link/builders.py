"""Event builders: pymavlink field values + frame header -> frozen events (SI units).

Each builder takes a message's field values in pymavlink's declaration order
(``cls.fieldnames``) and the frame header, and returns the event of
:mod:`gcs.link.events`; units are converted here and the names say the unit.
:data:`FAST_TYPES` holds, for the hot telemetry types, what decoding them with
``struct`` needs (pymavlink's own wire format, field order and CRC_EXTRA).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import events
from gcs.link.events import TelemetryEvent, Vec3

Header = tuple[int, int, int, float]
"""(sysid, compid, seq, rx_time_s) of a frame."""

# Each builder takes the field values in pymavlink's declaration order (cls.fieldnames)
# and the header, and returns an event; units are converted here (names say the unit).
Builder = Callable[[Sequence[Any], Header], TelemetryEvent]
_U16_MAX = 0xFFFF
_I16_MAX = 0x7FFF


def _b_heartbeat(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.Heartbeat(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        mav_type=v[0],
        autopilot=v[1],
        base_mode=v[2],
        custom_mode=v[3],
        system_status=v[4],
        mavlink_version=v[5],
    )


def _b_local_position_ned(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.LocalPositionNed(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        pos_ned_m=(v[1], v[2], v[3]),
        vel_ned_m_s=(v[4], v[5], v[6]),
    )


def _b_attitude(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.Attitude(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        rpy_rad=(v[1], v[2], v[3]),
        rates_frd_rad_s=(v[4], v[5], v[6]),
    )


def _b_global_position_int(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # MAVLink GLOBAL_POSITION_INT: lat/lon degE7, alt mm, v cm/s, hdg cdeg (UINT16_MAX unknown)
    return events.GlobalPositionInt(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        lat_deg=v[1] * 1e-7,
        lon_deg=v[2] * 1e-7,
        alt_amsl_m=v[3] * 1e-3,
        relative_alt_m=v[4] * 1e-3,
        vel_ned_m_s=(v[5] * 1e-2, v[6] * 1e-2, v[7] * 1e-2),
        hdg_deg=None if v[8] == _U16_MAX else v[8] * 1e-2,
    )


def _b_home_position(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.HomePosition(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        lat_deg=v[0] * 1e-7,
        lon_deg=v[1] * 1e-7,
        alt_amsl_m=v[2] * 1e-3,
        pos_ned_m=(v[3], v[4], v[5]),
        q=tuple(v[6]),
        time_usec=v[10],
    )


def _b_gps_global_origin(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # degE7, degE7, mm AMSL; time_usec is an extension (0 when absent)
    return events.GpsGlobalOrigin(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        lat_deg=v[0] * 1e-7,
        lon_deg=v[1] * 1e-7,
        alt_amsl_m=v[2] * 1e-3,
        time_usec=v[3] if len(v) > 3 else 0,
    )


def _b_sys_status(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.SysStatus(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        sensors_present=v[0],
        sensors_enabled=v[1],
        sensors_health=v[2],
        load_pct=v[3] * 0.1,
        voltage_battery_v=None if v[4] == _U16_MAX else v[4] * 1e-3,
        current_battery_a=None if v[5] == -1 else v[5] * 1e-2,
        battery_remaining_pct=None if v[6] == -1 else v[6],
        drop_rate_comm_pct=v[7] * 1e-2,
        errors_comm=v[8],
    )


def _b_extended_sys_state(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.ExtendedSysState(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], vtol_state=v[0], landed_state=v[1]
    )


def _masked_group(values: Sequence[float], mask: int, bits: int) -> Vec3 | None:
    if mask & bits == bits:
        return None
    b0 = bits & -bits  # lowest bit of the group
    return (
        0.0 if mask & b0 else float(values[0]),
        0.0 if mask & (b0 << 1) else float(values[1]),
        0.0 if mask & (b0 << 2) else float(values[2]),
    )


def _b_position_target_local_ned(v: Sequence[Any], h: Header) -> TelemetryEvent:
    mask = v[2]
    return events.PositionTargetLocalNed(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        time_boot_ms=v[0],
        coordinate_frame=v[1],
        type_mask=mask,
        pos_ned_m=_masked_group(v[3:6], mask, 0x007),
        vel_ned_m_s=_masked_group(v[6:9], mask, 0x038),
        acc_ned_m_s2=_masked_group(v[9:12], mask, 0x1C0),
        yaw_rad=None if mask & 0x400 else v[12],
        yaw_rate_rad_s=None if mask & 0x800 else v[13],
    )


def _b_system_time(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.SystemTime(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], time_unix_usec=v[0], time_boot_ms=v[1]
    )


def _b_timesync(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.Timesync(sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], tc1=v[0], ts1=v[1])


def _b_command_ack(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.CommandAck(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        command=v[0],
        result=v[1],
        progress=v[2],
        result_param2=v[3],
        target_system=v[4],
        target_component=v[5],
    )


def _text(x: Any) -> str:
    if isinstance(x, bytes | bytearray):
        return bytes(x).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(x)


def _b_param_value(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.ParamValue(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        param_id=_text(v[0]),
        param_value=float(v[1]),
        param_type=v[2],
        param_count=v[3],
        param_index=v[4],
    )


def _b_adsb_vehicle(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # ADSB_VEHICLE: degE7, altitude mm, heading cdeg, velocities cm/s
    return events.AdsbVehicle(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        icao_address=v[0],
        lat_deg=v[1] * 1e-7,
        lon_deg=v[2] * 1e-7,
        altitude_type=v[3],
        altitude_m=v[4] * 1e-3,
        heading_deg=v[5] * 1e-2,
        hor_velocity_m_s=v[6] * 1e-2,
        ver_velocity_m_s=v[7] * 1e-2,
        callsign=_text(v[8]),
        emitter_type=v[9],
        tslc_s=v[10],
        flags=v[11],
        squawk=v[12],
    )


def _b_battery_status(v: Sequence[Any], h: Header) -> TelemetryEvent:
    # BATTERY_STATUS: temperature cdegC (INT16_MAX unknown), voltages mV (UINT16_MAX unused),
    # current cA (-1 unknown), consumed mAh / hJ (-1 unknown)
    return events.BatteryStatus(
        sysid=h[0],
        compid=h[1],
        seq=h[2],
        rx_time_s=h[3],
        battery_id=v[0],
        battery_function=v[1],
        battery_type=v[2],
        temperature_c=None if v[3] == _I16_MAX else v[3] * 1e-2,
        cell_voltages_v=tuple(c * 1e-3 for c in v[4] if c != _U16_MAX),
        current_battery_a=None if v[5] == -1 else v[5] * 1e-2,
        current_consumed_mah=None if v[6] == -1 else v[6],
        energy_consumed_hj=None if v[7] == -1 else v[7],
        battery_remaining_pct=None if v[8] == -1 else v[8],
    )


def _b_statustext(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.StatusText(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], severity=v[0], text=_text(v[1])
    )


BUILDERS: dict[int, Builder] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: _b_heartbeat,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _b_local_position_ned,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: _b_attitude,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _b_global_position_int,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: _b_home_position,
    mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _b_gps_global_origin,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: _b_sys_status,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _b_extended_sys_state,
    mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _b_position_target_local_ned,
    mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: _b_system_time,
    mavlink2.MAVLINK_MSG_ID_TIMESYNC: _b_timesync,
    mavlink2.MAVLINK_MSG_ID_COMMAND_ACK: _b_command_ack,
    mavlink2.MAVLINK_MSG_ID_PARAM_VALUE: _b_param_value,
    mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE: _b_adsb_vehicle,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: _b_battery_status,
    mavlink2.MAVLINK_MSG_ID_STATUSTEXT: _b_statustext,
}


@dataclass(frozen=True, slots=True)
class FastType:
    crc_extra: int
    unpacker: struct.Struct
    wire_index: tuple[int, ...]  # declaration-order field i is unpacked value wire_index[i]
    builder: Builder


def _fast_type(msgid: int) -> FastType:
    cls = mavlink2.mavlink_map[msgid]
    if sum(cls.lengths) != len(cls.lengths):
        raise ValueError(f"{cls.msgname} has array fields; not for the fast path")
    return FastType(
        crc_extra=cls.crc_extra,
        unpacker=cls.unpacker,
        wire_index=tuple(cls.orders),
        builder=BUILDERS[msgid],
    )


FAST_TYPES: dict[int, FastType] = {
    mid: _fast_type(mid)
    for mid in (
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        mavlink2.MAVLINK_MSG_ID_ATTITUDE,
        mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
        mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,
        mavlink2.MAVLINK_MSG_ID_TIMESYNC,
    )
}


def build_other(v: Sequence[Any], h: Header) -> TelemetryEvent:
    return events.OtherMessage(
        sysid=h[0], compid=h[1], seq=h[2], rx_time_s=h[3], msgid=v[0], msg_type=v[1], fields=v[2]
    )
