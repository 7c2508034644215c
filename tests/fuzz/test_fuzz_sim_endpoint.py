"""Fuzz the simulator's MAVLink endpoint (:class:`vehicle_sim.endpoint.VehicleEndpoint`).

Uplink datagrams -- plausible and absurd commands (NaN setpoints, NaN/inf
command parameters), spoofed senders (sysid 0, the vehicle's own id),
MAVLink 1 and 2 mixed, bit flips, truncation, wrong CRCs, junk, oversized --
must never raise out of ``receive``, every non-empty datagram must move an
outcome counter, and the vehicle keeps flying finite states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bench.fuzz_long import fuzz_endpoint
from gcs.link import signing
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig
from vehicle_sim.endpoint import EndpointConfig, VehicleEndpoint
from vehicle_sim.params import ParamStore

T_UNIX = 1_765_000_000.0


def _endpoint(kind: str = "px4") -> VehicleEndpoint:
    ap = Autopilot(
        AutopilotConfig(role="controlled", setpoint_timeout_s=1.0),
        Airframe(),
        np.zeros(3),
        np.random.default_rng(0),
    )
    return VehicleEndpoint(
        config=EndpointConfig(sysid=1, kind=kind),  # type: ignore[arg-type]
        autopilot=ap,
        params=ParamStore(None),
        rng=np.random.default_rng(1),
    )


def test_seeded_mutation_6000_uplink_datagrams() -> None:
    out = fuzz_endpoint(6_000, np.random.default_rng(20261215))
    c = out["counters"]
    assert c["datagrams"] == 6_000
    # both sides exercised: commands got through, corruptions were counted
    assert c["rx:SET_POSITION_TARGET_LOCAL_NED"] > 100 and c["rx:COMMAND_LONG"] > 100
    for reason in ("bad_crc", "bad_data", "truncated", "own_sysid", "bad_setpoint", "wrong_target"):
        assert c[reason] > 0, reason


def _gcs_frame(msg: object, sysid: int = 255) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


ENC = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_absurd_setpoint_is_counted_and_not_flown(bad: float) -> None:
    ep = _endpoint()
    good = ENC.set_position_target_local_ned_encode(
        0, 1, 1, 1, 0b110111111000, 1.0, 2.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    ep.receive(_gcs_frame(good), T_UNIX)
    absurd = ENC.set_position_target_local_ned_encode(
        0, 1, 1, 1, 0b110111111000, bad, 2.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    ep.receive(_gcs_frame(absurd), T_UNIX + 0.1)
    assert ep.counters["bad_setpoint"] == 1
    for _ in range(40):
        ep.autopilot.step()
    assert np.all(np.isfinite(ep.autopilot.body.pos_ned_m))


@pytest.mark.parametrize("sysid", [1])
def test_own_sysid_spoofed_is_counted(sysid: int) -> None:
    ep = _endpoint()
    ep.receive(
        _gcs_frame(ENC.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), sysid), T_UNIX
    )
    assert ep.counters["own_sysid"] == 1 and not ep.autopilot.armed


@pytest.mark.parametrize("bad", [math.inf, -math.inf])
def test_do_set_mode_with_infinite_parameter_is_denied(bad: float) -> None:
    ep = _endpoint("px4")
    replies = ep.receive(
        _gcs_frame(ENC.command_long_encode(1, 1, 176, 0, 1, 4, bad, 0, 0, 0, 0)), T_UNIX
    )
    assert ep.counters["handler_error"] == 0
    rx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    acks = [m for r in replies for m in (rx.parse_buffer(r) or []) if m.get_type() == "COMMAND_ACK"]
    assert [a.command for a in acks] == [176]


def _unknown_v2_frame(msgid: int, payload: bytes, seq: int) -> bytes:
    header = bytes([0xFD, len(payload), 0, 0, seq, 255, 190]) + msgid.to_bytes(3, "little")
    return header + payload + b"\x00\x00"  # no CRC can be checked for an unknown id


def test_unknown_message_ids_do_not_grow_the_counters() -> None:
    ep = _endpoint()
    rng = np.random.default_rng(5)
    for i in range(500):
        msgid = int(rng.integers(20_000, 2**24))
        ep.receive(_unknown_v2_frame(msgid, rng.bytes(8), i % 256), T_UNIX)
    assert len(ep.counters) < 20


def test_signed_endpoint_handles_only_intact_signed_frames() -> None:
    """Mutated, unsigned and replayed frames into a signing vehicle: only intact ones act."""
    key = signing.key_from_passphrase("fuzz-key")
    ep = _endpoint()
    ep = VehicleEndpoint(
        config=ep.config,
        autopilot=ep.autopilot,
        params=ep.params,
        rng=np.random.default_rng(1),
        signing_key=key,
    )
    rng = np.random.default_rng(20261214)
    keyed = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    signing.configure_outgoing(keyed, key, now_unix_s=T_UNIX)
    plain = mavlink2.MAVLink(None, srcSystem=254, srcComponent=190)
    msgs = [
        ENC.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        ENC.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0b110111111000, 1.0, 2.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        ENC.heartbeat_encode(6, 8, 0, 0, 0, 3),
        ENC.timesync_encode(0, 1),
    ]
    intact = 0
    sent: list[bytes] = []
    for i in range(3_000):
        msg = msgs[int(rng.integers(len(msgs)))]
        kind = int(rng.integers(5))
        if kind == 0:  # intact, signed
            data = bytes(msg.pack(keyed))
            intact += 1
        elif kind == 1:  # unsigned
            data = bytes(msg.pack(plain))
        elif kind == 2 and sent:  # replay of anything sent before
            data = sent[int(rng.integers(len(sent)))]
        else:  # a signed frame with 1-3 bytes changed, or cut
            buf = bytearray(msg.pack(keyed))
            for _ in range(int(rng.integers(1, 4))):
                buf[int(rng.integers(len(buf)))] ^= int(rng.integers(1, 256))
            data = bytes(buf[: int(rng.integers(1, len(buf) + 1))] if kind == 4 else buf)
        sent.append(data)
        before = sum(ep.counters.values())
        ep.receive(data, T_UNIX + i * 1e-3)
        assert sum(ep.counters.values()) > before
        if i % 50 == 0:
            for _ in range(4):
                ep.autopilot.step()
    handled = sum(v for k, v in ep.counters.items() if k.startswith("rx:"))
    assert handled == ep.counters["sign_ok"] <= intact
    assert ep.counters["sign_unsigned"] > 0 and ep.counters["sign_replay"] > 0
    assert ep.counters["handler_error"] == 0
    assert np.all(np.isfinite(ep.autopilot.body.pos_ned_m))
