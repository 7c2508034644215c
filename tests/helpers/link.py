"""Link-layer test material shared by the codec and tracker tests: a fake clock's start, an
event feed for the tracker, a sender's packing, the codec's round-trip table, and the senders
a signed receiver refuses."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import events as ev
from gcs.link.tracker import VehicleTracker

NAN = float("nan")
PX4, APM, INVALID = 12, 3, 8
QUAD, GCS_TYPE, CAMERA = 2, 6, 30

T0 = 1_700_000_000.0  # a Unix time: our fake clock starts here


POS_NED_M = (1.0, 2.0, -3.0)  # where the fed vehicle is, unless told


def event_header(
    *, sysid: int = 1, compid: int = 1, seq: int = 0, rx_time_s: float = T0
) -> dict[str, Any]:
    """The fields every event starts with, as keywords."""
    return {"sysid": sysid, "compid": compid, "seq": seq, "rx_time_s": rx_time_s}


def heartbeat_event(
    header: dict[str, Any],
    *,
    autopilot: int = PX4,
    base: int = 1,
    custom: int = 0,
    mav_type: int = QUAD,
) -> ev.Heartbeat:
    """The HEARTBEAT of an active system: its type, autopilot and base and custom modes."""
    return ev.Heartbeat(
        **header,
        mav_type=mav_type,
        autopilot=autopilot,
        base_mode=base,
        custom_mode=custom,
        system_status=4,
        mavlink_version=3,
    )


def position_event(
    header: dict[str, Any], boot_ms: int, pos: tuple[float, float, float] = POS_NED_M
) -> ev.LocalPositionNed:
    """A LOCAL_POSITION_NED at ``pos`` (m), moving at (0.1, 0.2, 0.3) m/s."""
    return ev.LocalPositionNed(
        **header, time_boot_ms=boot_ms, pos_ned_m=pos, vel_ned_m_s=(0.1, 0.2, 0.3)
    )


class Feed:
    """Builds events for one vehicle with a running sequence number."""

    def __init__(self, tracker: VehicleTracker, sysid: int = 1, compid: int = 1) -> None:
        self.tracker, self.sysid, self.compid = tracker, sysid, compid
        self._seq = itertools.count()

    def _hdr(self, rx: float, seq: int | None, compid: int | None) -> dict[str, Any]:
        return event_header(
            sysid=self.sysid,
            compid=self.compid if compid is None else compid,
            seq=(next(self._seq) if seq is None else seq) % 256,
            rx_time_s=rx,
        )

    def heartbeat(
        self, rx: float, *, seq: int | None = None, compid: int | None = None, **mode: int
    ) -> None:
        """A :func:`heartbeat_event` received at ``rx``; ``mode``: its keywords."""
        self.tracker.ingest(heartbeat_event(self._hdr(rx, seq, compid), **mode))

    def position(
        self,
        rx: float,
        boot_ms: int,
        pos: tuple[float, float, float] = POS_NED_M,
        *,
        seq: int | None = None,
    ) -> None:
        self.tracker.ingest(position_event(self._hdr(rx, seq, None), boot_ms, pos))

    def system_time(self, rx: float, unix_usec: int, boot_ms: int) -> None:
        hdr = self._hdr(rx, None, None)
        self.tracker.ingest(ev.SystemTime(**hdr, time_unix_usec=unix_usec, time_boot_ms=boot_ms))

    def timesync(self, rx: float, tc1: int, ts1: int) -> None:
        self.tracker.ingest(ev.Timesync(**self._hdr(rx, None, None), tc1=tc1, ts1=ts1))

    def target(self, rx: float, boot_ms: int, pos: tuple[float, float, float]) -> None:
        """The echo of a position-only setpoint (``type_mask`` 0x0DF8) at ``pos`` (m): its other
        groups are ignored, so None."""
        ignored = dict.fromkeys(("vel_ned_m_s", "acc_ned_m_s2", "yaw_rad", "yaw_rate_rad_s"))
        self.tracker.ingest(
            ev.PositionTargetLocalNed(
                **self._hdr(rx, None, None),
                time_boot_ms=boot_ms,
                coordinate_frame=1,
                type_mask=0x0DF8,
                pos_ned_m=pos,
                **ignored,
            )
        )


def pack_next(mav: mavlink2.MAVLink, msg: Any, *, v1: bool = False) -> bytes:
    """``msg`` packed as ``mav``'s next frame (MAVLink 1 if ``v1``): ``mav.seq`` advances, as
    ``MAVLink.send`` advances it."""
    buf = bytes(msg.pack(mav, force_mavlink1=v1))
    mav.seq = (mav.seq + 1) % 256
    return buf


M = mavlink2.MAVLink(None, 1, 1)  # only used for its *_encode helpers
ROUND_TRIPS: list[tuple[str, Callable[[], Any], type, Callable[[Any], bool]]] = [
    ("heartbeat", lambda: M.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4, 3), ev.Heartbeat,
     lambda e: e.armed and e.mode_name == "OFFBOARD" and e.autopilot == 12),
    ("local_position_ned",
     lambda: M.local_position_ned_encode(1234, 1.5, -2.0, -10.0, 0.5, 0.25, -1.0),
     ev.LocalPositionNed,
     lambda e: e.time_boot_ms == 1234 and e.pos_ned_m == (1.5, -2.0, -10.0)
     and e.vel_ned_m_s == (0.5, 0.25, -1.0)),
    ("attitude", lambda: M.attitude_encode(99, 0.5, -0.25, 3.0, 0.125, 0.0, -0.5), ev.Attitude,
     lambda e: e.rpy_rad == (0.5, -0.25, 3.0) and e.rates_frd_rad_s == (0.125, 0.0, -0.5)),
    ("global_position_int",
     lambda: M.global_position_int_encode(5, 473977420, 85455940, 488000, 10000, 150, -250, 10,
                                          9000),
     ev.GlobalPositionInt,
     lambda e: abs(e.lat_deg - 47.397742) < 1e-9 and abs(e.alt_amsl_m - 488.0) < 1e-9
     and e.relative_alt_m == 10.0 and e.vel_ned_m_s == (1.5, -2.5, 0.1) and e.hdg_deg == 90.0),
    ("home_position",
     lambda: M.home_position_encode(473977420, 85455940, 488000, 0.0, 0.0, 0.0, [1, 0, 0, 0],
                                    0.0, 0.0, 0.0, 777),
     ev.HomePosition, lambda e: e.time_usec == 777 and e.alt_amsl_m == 488.0),
    ("sys_status", lambda: M.sys_status_encode(7, 7, 5, 250, 12600, 150, 80, 10, 1, 0, 0, 0, 0),
     ev.SysStatus,
     lambda e: e.load_pct == 25.0 and e.voltage_battery_v == 12.6 and e.current_battery_a == 1.5
     and e.battery_remaining_pct == 80),
    ("extended_sys_state", lambda: M.extended_sys_state_encode(0, 2), ev.ExtendedSysState,
     lambda e: e.landed_state == 2),
    ("position_target_local_ned",
     lambda: M.position_target_local_ned_encode(50, 1, 0x0DC0, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0,
                                                NAN, NAN, NAN, NAN, NAN),
     ev.PositionTargetLocalNed,
     lambda e: e.pos_ned_m == (1.0, 2.0, -3.0) and e.vel_ned_m_s == (0.5, 0.0, 0.0)
     and e.acc_ned_m_s2 is None and e.yaw_rad is None and e.type_mask == 0x0DC0),
    ("system_time", lambda: M.system_time_encode(1_700_000_000_123_456, 4321), ev.SystemTime,
     lambda e: e.time_unix_usec == 1_700_000_000_123_456 and e.time_boot_ms == 4321),
    ("timesync", lambda: M.timesync_encode(55, 1_700_000_000_000_000_000), ev.Timesync,
     lambda e: e.tc1 == 55 and e.ts1 == 1_700_000_000_000_000_000 and not e.is_request),
    ("command_ack", lambda: M.command_ack_encode(400, 0), ev.CommandAck,
     lambda e: e.command == 400 and e.result == 0),
    ("param_value", lambda: M.param_value_encode(b"SIM_LAT_UP_MS", 150.0, 9, 40, 3),
     ev.ParamValue, lambda e: e.param_id == "SIM_LAT_UP_MS" and e.param_value == 150.0),
    ("adsb_vehicle",
     lambda: M.adsb_vehicle_encode(0xABCDEF, 473977420, 85455940, 0, 500000, 18000, 2500, -100,
                                   b"DLH123", 1, 2, 3, 7000),
     ev.AdsbVehicle,
     lambda e: e.callsign == "DLH123" and e.heading_deg == 180.0 and e.hor_velocity_m_s == 25.0),
    ("battery_status",
     lambda: M.battery_status_encode(0, 1, 1, 2500, [4100, 4100, 4100] + [65535] * 7, 1000,
                                     500, -1, 75),
     ev.BatteryStatus,
     lambda e: e.cell_voltages_v == (4.1, 4.1, 4.1) and e.temperature_c == 25.0
     and e.energy_consumed_hj is None and e.battery_remaining_pct == 75),
    ("statustext", lambda: M.statustext_encode(4, b"EKF ok"), ev.StatusText,
     lambda e: e.text == "EKF ok" and e.severity == 4),
    ("other (VIBRATION)", lambda: M.vibration_encode(1, 0.1, 0.2, 0.3, 0, 0, 0), ev.OtherMessage,
     lambda e: e.msg_type == "VIBRATION" and e.msgid == 241 and e.fields["clipping_0"] == 0),
]  # fmt: skip
EACH_ROUND_TRIP = pytest.mark.parametrize(
    ("name", "make", "cls", "check"), ROUND_TRIPS, ids=[r[0] for r in ROUND_TRIPS]
)
"""A test's parameters: each row of :data:`ROUND_TRIPS`, named by its first column."""


def each_unauthenticated_sender(
    wrong_key: bytes, *, unsigned: str, bad_signature: str
) -> pytest.MarkDecorator:
    """A test's parameters ``sender_key, reason``: a sender that does not sign (``None``; its
    frames counted as ``unsigned``) and one that signs with ``wrong_key`` (``bad_signature``),
    with the ids ``unsigned`` and ``wrong_key``."""
    return pytest.mark.parametrize(
        ("sender_key", "reason"),
        [(None, unsigned), (wrong_key, bad_signature)],
        ids=["unsigned", "wrong_key"],
    )
