"""The vehicle's MAVLink endpoint, sans-I/O: packets in, packets out, against the real autopilot."""

from __future__ import annotations

import hashlib
import math
import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home, global_to_ned, ned_to_global
from gcs.link import signing
from gcs.link.signing import SignatureVerifier
from tests.helpers.link import each_unauthenticated_sender, pack_next
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig, FlightMode
from vehicle_sim.endpoint import EndpointConfig, VehicleEndpoint
from vehicle_sim.intruder import IntruderBehaviour
from vehicle_sim.params import ParamStore
from vehicle_sim.telemetry import CAPABILITIES, quat_to_euler

M = mavlink2
SYSID = 1
T_UNIX = 1_765_000_000.0


class Gcs:
    """A GCS's codec: packs our requests, parses the endpoint's replies."""

    def __init__(self, sysid: int = 255) -> None:
        self.tx = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.rx = M.MAVLink(None, srcSystem=sysid, srcComponent=190)

    def pack(self, msg: Any) -> bytes:
        return pack_next(self.tx, msg)

    def parse(self, packets: list[bytes]) -> list[Any]:
        out: list[Any] = []
        for p in packets:
            out += self.rx.parse_buffer(p) or []
        assert all(m.get_type() != "BAD_DATA" for m in out)
        return out

    def command(
        self, ep: VehicleEndpoint, command: int, *params: float, target: int = SYSID
    ) -> list[Any]:
        p = [*params, *([0.0] * (7 - len(params)))]
        msg = M.MAVLink_command_long_message(target, 1, command, 0, *p)
        return self.parse(ep.receive(self.pack(msg), T_UNIX))

    def send(self, ep: VehicleEndpoint, msg: Any) -> list[Any]:
        return self.parse(ep.receive(self.pack(msg), T_UNIX))


def make_endpoint(
    kind: str = "px4", role: str = "controlled", params: dict[str, float] | None = None
) -> VehicleEndpoint:
    rng = np.random.default_rng(0)
    if role == "intruder":
        cfg = AutopilotConfig(role="intruder", intruder=IntruderBehaviour(), start_in_air=True)
        start = np.array([0.0, 8.0, -10.0])
    else:
        cfg = AutopilotConfig(role="controlled", setpoint_timeout_s=1.0)
        start = np.array([-2.0, 8.0, 0.0])
    ap = Autopilot(cfg, Airframe(), start, rng)
    return VehicleEndpoint(
        config=EndpointConfig(sysid=SYSID, kind=kind),  # type: ignore[arg-type]
        autopilot=ap,
        params=ParamStore(params),
        rng=rng,
    )


def acks(msgs: list[Any]) -> list[tuple[int, int]]:
    return [(m.command, m.result) for m in msgs if m.get_type() == "COMMAND_ACK"]


def step(ep: VehicleEndpoint, seconds: float) -> None:
    for _ in range(round(seconds * 400)):
        ep.autopilot.step()


@pytest.mark.parametrize("command", [31000, 1, 20, 178, 246, 2500, 65535])
@pytest.mark.parametrize("kind", ["px4", "ardupilot"])
def test_unknown_command_long_acked_unsupported(command: int, kind: str) -> None:
    ep = make_endpoint(kind)
    g = Gcs()
    assert acks(g.command(ep, command, 1, 2, 3)) == [(command, M.MAV_RESULT_UNSUPPORTED)]


def test_unknown_command_int_acked_unsupported() -> None:
    ep = make_endpoint()
    g = Gcs()
    msg = M.MAVLink_command_int_message(SYSID, 1, 6, 31010, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert acks(g.send(ep, msg)) == [(31010, M.MAV_RESULT_UNSUPPORTED)]


def test_command_for_another_system_is_counted_not_acked() -> None:
    ep = make_endpoint()
    g = Gcs()
    assert g.command(ep, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=7) == []
    assert ep.counters["wrong_target"] == 1 and not ep.autopilot.armed


def test_arm_takeoff_mode_land_sequence_px4() -> None:
    ep = make_endpoint("px4")
    g = Gcs()
    nan = math.nan
    assert acks(g.command(ep, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [(400, 0)]
    assert ep.autopilot.armed
    base, _ = ep.encoded_mode()
    assert base & M.MAV_MODE_FLAG_SAFETY_ARMED
    # PX4 style: NaN altitude = default takeoff altitude
    assert acks(g.command(ep, M.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan)) == [
        (22, 0)
    ]
    step(ep, 8.0)
    assert ep.autopilot.body.pos_ned_m[2] == pytest.approx(-10.0, abs=0.5)
    # MAVSDK's DO_SET_MODE for PX4 AUTO.LOITER: base, main 4, sub 3
    assert acks(g.command(ep, M.MAV_CMD_DO_SET_MODE, 1, 4, 3)) == [(176, 0)]
    assert ep.autopilot.mode == FlightMode.HOLD
    assert ep.encoded_mode()[1] == (4 << 16) | (3 << 24)
    assert acks(g.command(ep, M.MAV_CMD_DO_SET_MODE, 1, 5, 0)) == [
        (176, M.MAV_RESULT_UNSUPPORTED)
    ]  # ACRO: not a mode we fly
    assert acks(g.command(ep, M.MAV_CMD_NAV_LAND)) == [(21, 0)]
    assert ep.autopilot.mode == FlightMode.LAND
    # disarm in the air refused, forced accepted
    assert acks(g.command(ep, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)) == [(400, 2)]
    assert acks(g.command(ep, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)) == [(400, 0)]
    assert not ep.autopilot.armed


def test_set_mode_message_ardupilot_guided_and_reposition() -> None:
    ep = make_endpoint("ardupilot")
    g = Gcs()
    g.command(ep, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert acks(g.command(ep, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)) == [(22, 0)]
    assert ep.encoded_mode()[1] == 4  # ArduCopter takes off in GUIDED
    step(ep, 6.0)
    assert ep.autopilot.body.pos_ned_m[2] == pytest.approx(-5.0, abs=0.5)
    out = g.send(ep, M.MAVLink_set_mode_message(SYSID, 1, 5))  # LOITER
    assert acks(out) == [(176, 0)] and ep.autopilot.mode == FlightMode.HOLD
    # MAVProxy 'guided LAT LON ALT': COMMAND_INT DO_REPOSITION, relative altitude
    goal = np.array([3.0, 12.0, -6.0])
    lat, lon, _ = ned_to_global(goal, ep.config.home)
    msg = M.MAVLink_command_int_message(
        SYSID,
        1,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        M.MAV_CMD_DO_REPOSITION,
        0,
        0,
        -1,
        1,
        0,
        math.nan,
        round(lat * 1e7),
        round(lon * 1e7),
        6.0,
    )
    assert acks(g.send(ep, msg)) == [(192, 0)]
    assert ep.autopilot.mode == FlightMode.GUIDED and ep.encoded_mode()[1] == 4
    step(ep, 10.0)
    assert np.linalg.norm(ep.autopilot.body.pos_ned_m - goal) < 0.3


def test_position_target_type_masks() -> None:
    ep = make_endpoint("px4")
    g = Gcs()
    g.command(ep, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    g.command(ep, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan)
    step(ep, 6.0)
    # MAVSDK set_position_ned: type_mask 0x09F8 (position + yaw)
    sp = M.MAVLink_set_position_target_local_ned_message(
        0, SYSID, 1, M.MAV_FRAME_LOCAL_NED, 0x09F8, 3.0, 8.0, -10.0, 0, 0, 0, 0, 0, 0, 0.5, 0
    )
    assert g.send(ep, sp) == []
    assert acks(g.command(ep, M.MAV_CMD_DO_SET_MODE, 1, 6, 0)) == [(176, 0)]
    assert ep.encoded_mode()[1] == 393216
    tgt = ep.autopilot.current_target
    assert tgt.pos_ned_m is not None and list(tgt.pos_ned_m) == [3.0, 8.0, -10.0]
    assert tgt.yaw_rad == pytest.approx(0.5)
    # the applied target is echoed in POSITION_TARGET_LOCAL_NED
    pt = g.parse([ep._pack(ep._position_target(T_UNIX))])[0]
    assert pt.type_mask & 0b111 == 0 and not pt.type_mask & (1 << 10)
    assert pt.yaw == pytest.approx(0.5)
    assert (pt.x, pt.y, pt.z) == (3.0, 8.0, -10.0)
    # velocity-only target (ArduCopter mask 0x0DC7)
    sp = M.MAVLink_set_position_target_local_ned_message(
        0, SYSID, 1, M.MAV_FRAME_LOCAL_NED, 0x0DC7, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0
    )
    g.send(ep, sp)
    tgt = ep.autopilot.current_target
    assert tgt.vel_ned_m_s is not None and list(tgt.vel_ned_m_s) == [1.0, 0.0, 0.0]
    # NaN in a used field, everything ignored, or a global frame: refused and counted
    for frame, mask, x in [(1, 0x09F8, math.nan), (1, 0x0FFF, 0.0), (5, 0x09F8, 1.0)]:
        sp = M.MAVLink_set_position_target_local_ned_message(
            0, SYSID, 1, frame, mask, x, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )
        g.send(ep, sp)
    assert ep.counters["bad_setpoint"] == 3


def test_intruder_ignores_setpoints_and_guided() -> None:
    ep = make_endpoint("px4", role="intruder")
    g = Gcs()
    assert ep.autopilot.armed and ep.autopilot.mode == FlightMode.AUTO
    assert ep.encoded_mode()[1] == (4 << 16) | (4 << 24)
    assert acks(g.command(ep, M.MAV_CMD_DO_SET_MODE, 1, 6, 0))[0][1] != 0


def test_heartbeat_and_streams_at_default_rates() -> None:
    ep = make_endpoint("ardupilot")
    g = Gcs()
    counts: dict[str, int] = {}
    for _ in range(400 * 2):  # 2 s of simulation
        ep.autopilot.step()
        for m in g.parse(ep.poll(T_UNIX)):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    assert counts["HEARTBEAT"] in (2, 3)
    assert 95 <= counts["LOCAL_POSITION_NED"] <= 101
    assert 95 <= counts["ATTITUDE"] <= 101
    for name in (
        "SYS_STATUS",
        "GLOBAL_POSITION_INT",
        "HOME_POSITION",
        "EXTENDED_SYS_STATE",
        "POSITION_TARGET_LOCAL_NED",
        "SYSTEM_TIME",
        "BATTERY_STATUS",
    ):
        assert counts.get(name, 0) >= 1, name
    hb = g.parse([ep._pack(ep._heartbeat(T_UNIX))])[0]
    assert (hb.type, hb.autopilot, hb.custom_mode) == (M.MAV_TYPE_QUADROTOR, 3, 0)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.system_status == M.MAV_STATE_STANDBY
    st_ = g.parse([ep._pack(ep._sys_status(T_UNIX))])[0]
    assert st_.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    t = g.parse([ep._pack(ep._system_time(T_UNIX))])[0]
    assert t.time_unix_usec == int(T_UNIX * 1e6) and t.time_boot_ms == 2000
    lp = g.parse([ep._pack(ep._local_position(T_UNIX))])[0]
    assert (lp.x, lp.y) == pytest.approx((-2.0, 8.0), abs=1e-3)


def test_set_message_interval_changes_rate_disable_and_default() -> None:
    ep = make_endpoint()
    g = Gcs()
    lpn = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED

    def count(seconds: float) -> int:
        n = 0
        for _ in range(round(400 * seconds)):
            ep.autopilot.step()
            n += sum(m.get_type() == "LOCAL_POSITION_NED" for m in g.parse(ep.poll(T_UNIX)))
        return n

    assert acks(g.command(ep, M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 100_000)) == [(511, 0)]
    assert 9 <= count(1.0) <= 11
    assert acks(g.command(ep, M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, -1)) == [(511, 0)]
    assert count(1.0) == 0
    g.command(ep, M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 0)
    assert 49 <= count(1.0) <= 51
    out = g.command(ep, M.MAV_CMD_GET_MESSAGE_INTERVAL, lpn)
    mi = [m for m in out if m.get_type() == "MESSAGE_INTERVAL"]
    assert mi[0].interval_us == 20_000
    assert acks(g.command(ep, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)) == [(511, 3)]


@pytest.mark.parametrize("kind", ["px4", "ardupilot"])
def test_request_message(kind: str) -> None:
    ep = make_endpoint(kind)
    g = Gcs()
    out = g.command(ep, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert out[0].get_type() == "COMMAND_ACK" and out[0].result == 0
    av = out[1]
    assert av.get_type() == "AUTOPILOT_VERSION" and av.capabilities == CAPABILITIES
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    out = g.command(ep, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    hp = out[1]
    assert hp.latitude == round(Home().lat_deg * 1e7) and hp.altitude == 488_000
    out = g.command(ep, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    assert out[1].landed_state == 1
    assert acks(g.command(ep, M.MAV_CMD_REQUEST_MESSAGE, 12345)) == [(512, 3)]


def test_timesync_and_ping() -> None:
    ep = make_endpoint()
    g = Gcs()
    step(ep, 0.5)
    out = g.send(ep, M.MAVLink_timesync_message(0, 123456789))
    assert len(out) == 1 and out[0].ts1 == 123456789 and out[0].tc1 == 500_000_000
    assert g.send(ep, M.MAVLink_timesync_message(5, 1)) == []  # a reply, not a request
    out = g.send(ep, M.MAVLink_ping_message(42, 7, 0, 0))
    assert (out[0].time_usec, out[0].seq, out[0].target_system, out[0].target_component) == (
        42,
        7,
        255,
        190,
    )


def test_parameter_protocol() -> None:
    ep = make_endpoint(params={"SIM_LAT_UP_MS": 50})
    g = Gcs()
    out = g.send(ep, M.MAVLink_param_request_list_message(SYSID, 1))
    assert len(out) == ep.params.count
    assert [m.param_index for m in out] == list(range(ep.params.count))
    byname = {m.param_id: m for m in out}
    assert byname["SIM_LAT_UP_MS"].param_value == 50.0
    assert all(m.param_count == ep.params.count for m in out)
    # types as declared: integers INT32 (their value C-cast to the float), the rest REAL32
    for m in out:
        integer = ep.params.is_integer(m.param_index)
        assert m.param_type == (M.MAV_PARAM_TYPE_INT32 if integer else M.MAV_PARAM_TYPE_REAL32)
    assert byname["SYSID_MYGCS"].param_type == M.MAV_PARAM_TYPE_INT32
    assert byname["SIM_LAT_UP_MS"].param_type == M.MAV_PARAM_TYPE_REAL32
    out = g.send(ep, M.MAVLink_param_request_read_message(SYSID, 1, b"SIM_LOSS_UP", -1))
    assert out[0].param_id == "SIM_LOSS_UP"
    out = g.send(ep, M.MAVLink_param_request_read_message(SYSID, 1, b"", 0))
    assert out[0].param_index == 0
    out = g.send(ep, M.MAVLink_param_set_message(SYSID, 1, b"SIM_LAT_DN_MS", 250.0, 9))
    assert out[0].param_value == 250.0 and ep.params.get("SIM_LAT_DN_MS") == 250.0
    out = g.send(ep, M.MAVLink_param_set_message(SYSID, 1, b"SIM_LOSS_UP", 400.0, 9))
    assert out[0].param_value == 0.0  # refused: the reply reports the unchanged value
    assert g.send(ep, M.MAVLink_param_set_message(SYSID, 1, b"NO_SUCH", 1.0, 9)) == []


def test_gcs_heartbeat_feeds_failsafe() -> None:
    ep = make_endpoint()
    g = Gcs()
    step(ep, 0.25)
    assert ep.autopilot.last_gcs_heartbeat_time_s is None
    g.send(ep, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    assert ep.autopilot.last_gcs_heartbeat_time_s == pytest.approx(0.25)
    # a heartbeat from another vehicle is not a GCS heartbeat
    step(ep, 0.25)
    g.send(ep, M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, 12, 0, 0, 0, 3))
    assert ep.autopilot.last_gcs_heartbeat_time_s == pytest.approx(0.25)


def test_garbage_bad_crc_and_foreign_packets_are_counted() -> None:
    ep = make_endpoint()
    g = Gcs()
    rng = np.random.default_rng(11)
    good = g.pack(M.MAVLink_timesync_message(0, 1))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    assert ep.receive(bytes(bad_crc), T_UNIX) == []
    assert ep.counters["bad_crc"] == 1
    ep.receive(b"hello, not mavlink", T_UNIX)
    assert ep.counters["bad_data"] >= 1
    assert ep.receive(good[:7], T_UNIX) == []  # truncated packet
    assert ep.counters["truncated"] == 1
    # own sysid echo is ignored
    own = M.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    assert ep.receive(bytes(M.MAVLink_timesync_message(0, 1).pack(own)), T_UNIX) == []
    assert ep.counters["own_sysid"] == 1
    for _ in range(200):
        ep.receive(rng.bytes(int(rng.integers(1, 300))), T_UNIX)
    # the endpoint still answers afterwards
    out = g.parse(ep.receive(good, T_UNIX))
    assert [m.get_type() for m in out] == ["TIMESYNC"]
    assert ep.bad_datagram_count > 0


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=0, max_size=400))
def test_fuzz_receive_never_raises(data: bytes) -> None:
    ep = _FUZZ_EP
    ep.receive(data, T_UNIX)
    ep.receive(b"\xfd" + data, T_UNIX)


_FUZZ_EP = make_endpoint()


def test_position_noise_bounded() -> None:
    ep = make_endpoint(params={"SIM_POS_NOISE": 0.5})
    true = np.asarray(ep.autopilot.body.pos_ned_m)
    errs = np.array([np.linalg.norm(ep._reported_pos_ned_m() - true) for _ in range(2000)])
    assert errs.max() <= 0.5 and errs.max() > 0.45
    # uniform in the ball: P(|e| <= r/2) = 1/8
    assert abs(np.mean(errs <= 0.25) - 0.125) < 0.03


@settings(max_examples=50, deadline=None)
@given(n=st.floats(-2000, 2000), e=st.floats(-2000, 2000), d=st.floats(-500, 100))
def test_flat_earth_round_trip(n: float, e: float, d: float) -> None:
    home = Home()
    lat, lon, alt = ned_to_global(np.array([n, e, d]), home)
    assert alt == pytest.approx(home.alt_m - d)
    back = global_to_ned(lat, lon, alt, home)
    assert back == pytest.approx([n, e, d], abs=1e-6)


def test_flat_earth_scale() -> None:
    # one degree of latitude is ~111.2 km on the mean sphere
    lat, _, _ = ned_to_global(np.array([111_195.08, 0.0, 0.0]), Home(lat_deg=0.0, lon_deg=0.0))
    assert lat == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize(
    ("quat", "euler"),
    [
        ((1, 0, 0, 0), (0, 0, 0)),
        ((math.cos(0.25), 0, 0, math.sin(0.25)), (0, 0, 0.5)),
        ((math.cos(0.1), math.sin(0.1), 0, 0), (0.2, 0, 0)),
        ((math.cos(0.15), 0, math.sin(0.15), 0), (0, 0.3, 0)),
    ],
)
def test_quat_to_euler(quat: tuple[float, ...], euler: tuple[float, ...]) -> None:
    assert quat_to_euler(np.array(quat)) == pytest.approx(euler, abs=1e-12)


def test_mavlink_ftp_is_refused_with_a_nak() -> None:
    """MAVProxy tries MAVFTP for parameters first: a NAK makes it fall back at once."""
    ep = make_endpoint("ardupilot")
    g = Gcs()
    req = struct.pack("<HBBBBBBI", 7, 0, 4, 12, 0, 0, 0, 0) + b"@PARAM/param.pck"
    payload = list(req) + [0] * (251 - len(req))
    out = g.send(ep, M.MAVLink_file_transfer_protocol_message(0, SYSID, 1, payload))
    assert len(out) == 1 and out[0].target_system == 255
    seq, _session, opcode, size, req_opcode, *_ = struct.unpack_from(
        "<HBBBBBBI", bytes(out[0].payload)
    )
    assert (seq, opcode, size, req_opcode, out[0].payload[12]) == (8, 129, 1, 4, 10)


# ------------------------------------------------------------------ signing

KEY = hashlib.sha256(b"endpoint-test-key").digest()
OTHER_KEY = hashlib.sha256(b"someone-else").digest()


class SignedGcs(Gcs):
    """A GCS whose packer signs with ``key`` and whose parser verifies with ``verify_key``."""

    def __init__(
        self,
        key: bytes | None,
        sysid: int = 255,
        verify_key: bytes | None = KEY,
        now: float = T_UNIX,
    ) -> None:
        super().__init__(sysid)
        signing.configure_outgoing(self.tx, key, now_unix_s=now)
        self.rx.signing.secret_key = verify_key


def make_signed_endpoint(key: bytes | None = KEY) -> VehicleEndpoint:
    rng = np.random.default_rng(0)
    ap = Autopilot(
        AutopilotConfig(role="controlled", setpoint_timeout_s=1.0),
        Airframe(),
        np.array([-2.0, 8.0, 0.0]),
        rng,
    )
    return VehicleEndpoint(
        config=EndpointConfig(sysid=SYSID),
        autopilot=ap,
        params=ParamStore(None),
        rng=rng,
        signing_key=key,
    )


def _arm_msg() -> Any:
    return M.MAVLink_command_long_message(
        SYSID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )


def test_signed_endpoint_accepts_key_holders_and_signs_everything() -> None:
    ep = make_signed_endpoint()
    g = SignedGcs(KEY)
    assert ep.signing_enabled and ep.signing_key_id == signing.key_id(KEY)
    replies = ep.receive(g.pack(_arm_msg()), T_UNIX)
    assert replies and all(signing.is_signed(p) for p in replies)
    assert acks(g.parse(replies)) == [(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED)]
    assert ep.autopilot.armed
    step(ep, 0.5)
    streamed = ep.poll(T_UNIX + 0.5)
    assert streamed and all(signing.is_signed(p) for p in streamed)
    # the timestamps follow the wall clock handed in, not the packer's start value
    ver = SignatureVerifier(KEY)
    assert all(ver.check(p, T_UNIX + 0.5) == "ok" for p in streamed)
    assert ver.timestamp >= signing.signing_timestamp(T_UNIX + 0.5)
    assert ep.counters["sign_ok"] == 1 and ep.signing_rejected_count == 0


@each_unauthenticated_sender(
    OTHER_KEY, unsigned="sign_unsigned", bad_signature="sign_bad_signature"
)
def test_signed_endpoint_refuses_unsigned_and_wrong_key(
    sender_key: bytes | None, reason: str
) -> None:
    ep = make_signed_endpoint()
    g = SignedGcs(sender_key)
    assert ep.receive(g.pack(_arm_msg()), T_UNIX) == []
    assert (
        ep.receive(g.pack(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3)), T_UNIX) == []
    )
    assert ep.receive(g.pack(M.MAVLink_timesync_message(0, 5)), T_UNIX) == []
    assert not ep.autopilot.armed
    assert ep.autopilot.last_gcs_heartbeat_time_s is None  # no failsafe feeding either
    assert ep.counters[reason] == 3 and ep.signing_rejected_count == 3
    assert ep.bad_datagram_count == 3  # reported as SYS_STATUS.errors_comm
    assert not any(k.startswith("rx:") for k in ep.counters)  # nothing was parsed


def test_signed_endpoint_refuses_replay_and_stale_frames() -> None:
    ep = make_signed_endpoint()
    g = SignedGcs(KEY)
    frame = g.pack(_arm_msg())
    assert ep.receive(frame, T_UNIX)
    ep.receive(
        g.pack(
            M.MAVLink_command_long_message(
                SYSID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
            )
        ),
        T_UNIX,
    )
    assert not ep.autopilot.armed
    assert ep.receive(frame, T_UNIX + 1) == []  # the captured arm command, verbatim
    assert not ep.autopilot.armed and ep.counters["sign_replay"] == 1
    old = SignedGcs(KEY, sysid=254, now=T_UNIX - 120)  # a new stream two minutes late
    assert ep.receive(old.pack(_arm_msg()), T_UNIX) == []
    assert ep.counters["sign_stale_timestamp"] == 1 and not ep.autopilot.armed


def test_signed_endpoint_mixed_datagram_and_line_noise() -> None:
    ep = make_signed_endpoint()
    good = SignedGcs(KEY)
    bad = SignedGcs(None)
    ts = good.pack(M.MAVLink_timesync_message(0, 7))
    noisy = bytearray(good.pack(M.MAVLink_timesync_message(0, 8)))
    noisy[12] ^= 0x40  # a payload bit flipped on the way: CRC and signature both fail
    radio = bad.pack(M.MAVLink_radio_status_message(200, 190, 100, 50, 40, 0, 0))
    data = bad.pack(_arm_msg()) + ts + bytes(noisy) + radio + b"junk" + ts[:9]
    out = good.parse(ep.receive(data, T_UNIX))
    assert [m.get_type() for m in out] == ["TIMESYNC"]
    assert out[0].ts1 == 7
    c = ep.counters
    assert c["sign_unsigned"] == 1 and c["bad_crc"] == 1 and c["sign_ok"] == 1
    assert c["sign_unsigned_allowed"] == 1 and c["rx:RADIO_STATUS"] == 1  # what radios inject
    assert c["bad_data"] >= 1 and c["truncated"] == 1
    assert not ep.autopilot.armed


def _setup(key: bytes, timestamp: int, target: int = SYSID) -> Any:
    return M.MAVLink_setup_signing_message(target, 1, list(key), timestamp)


def test_setup_signing_provisions_rotates_and_removes_the_key() -> None:
    ep = make_signed_endpoint(None)
    assert not ep.signing_enabled and ep.signing_key_id is None
    plain = SignedGcs(None)
    ts0 = signing.signing_timestamp(T_UNIX)
    # broadcast and all-zero-key-with-timestamp requests are refused
    assert plain.send(ep, _setup(KEY, ts0, target=0)) == []
    assert plain.send(ep, _setup(bytes(32), ts0)) == []
    assert not ep.signing_enabled and ep.counters["setup_signing_refused"] == 1
    # as MAVProxy's `signing setup`: unsigned while signing is off, no reply
    assert plain.send(ep, _setup(KEY, ts0 + 500_000)) == []
    assert ep.signing_key_id == signing.key_id(KEY)
    # from now on unsigned is refused and what the vehicle sends is signed
    assert ep.receive(plain.pack(_arm_msg()), T_UNIX) == []
    assert ep.counters["sign_unsigned"] == 1
    keyed = SignedGcs(KEY)
    replies = ep.receive(keyed.pack(M.MAVLink_timesync_message(0, 1)), T_UNIX)
    assert [signing.is_signed(p) for p in replies] == [True]
    # the outgoing timestamp starts at the initial timestamp given (ahead of the clock)
    assert SignatureVerifier(KEY).check(replies[0], T_UNIX) == "ok"
    assert int.from_bytes(replies[0][-12:-6], "little") >= ts0 + 500_000
    # an unsigned or wrong-key SETUP_SIGNING cannot take over or turn signing off
    assert ep.receive(plain.pack(_setup(OTHER_KEY, ts0)), T_UNIX) == []
    assert ep.receive(SignedGcs(OTHER_KEY).pack(_setup(bytes(32), 0)), T_UNIX) == []
    assert ep.signing_key_id == signing.key_id(KEY)
    # rotation signed with the current key
    assert ep.receive(keyed.pack(_setup(OTHER_KEY, ts0)), T_UNIX) == []
    assert ep.signing_key_id == signing.key_id(OTHER_KEY)
    assert ep.receive(keyed.pack(_arm_msg()), T_UNIX) == []  # the old key no longer works
    rotated = SignedGcs(OTHER_KEY, verify_key=OTHER_KEY)
    assert ep.receive(rotated.pack(_arm_msg()), T_UNIX) and ep.autopilot.armed
    # removal (MAVProxy `signing remove`: zero key, timestamp 0), signed
    assert ep.receive(rotated.pack(_setup(bytes(32), 0)), T_UNIX) == []
    assert not ep.signing_enabled
    out = ep.receive(plain.pack(M.MAVLink_timesync_message(0, 2)), T_UNIX)
    assert [signing.is_signed(p) for p in out] == [False]
    assert ep.counters["setup_signing_on"] == 2 and ep.counters["setup_signing_off"] == 1
