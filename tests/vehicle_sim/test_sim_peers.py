"""The simulator answers like an autopilot (issue 17 point 6), over real UDP on 127.0.0.1:
its streams go to its GCS and to ground stations that announce themselves, not to anyone
who sends a byte; ``SYSID_MYGCS`` decides whose heartbeats feed the failsafe (ArduPilot
kind) and who may set the signing key; ``SYSID_ENFORCE`` who may command it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.helpers.runs import connect

M = mavlink2
MavPeer = Any
SimProcess = Any
pytestmark = pytest.mark.integration


def test_a_stranger_is_sent_no_telemetry(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    """Garbage or a vehicle's HEARTBEAT: nothing back. A PING: its answer, no stream. A
    ground station's HEARTBEAT: the streams."""
    sim, gcs = connect(start_sim, mav_peer)
    garbage, pinger, station = mav_peer(), mav_peer(sysid=200), mav_peer(sysid=250)
    for p in (garbage, pinger, station):
        p.target = gcs.target
    garbage.send_raw(b"\x00")
    garbage.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, 12, 0, 0, 0, 3))
    pinger.send(M.MAVLink_ping_message(1, 7, 0, 0))
    station.send(station.heartbeat())
    assert garbage.collect(1.5) == []
    got = [m.get_type() for _, m in pinger.collect(1.5)]
    assert got == ["PING"]  # the answer to its request, and nothing else
    assert station.wait_for("LOCAL_POSITION_NED", 2.0) is not None
    assert gcs.wait_for("HEARTBEAT", 2.0) is not None  # the configured GCS as always
    stats = sim.stop_and_endpoint_counters()
    assert stats["rx:PING"] == 1


@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_only_sysid_mygcs_feeds_the_ardupilot_failsafe(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], kind: str
) -> None:
    sim, gcs = connect(start_sim, mav_peer, "--autopilot", kind)
    other = mav_peer(sysid=250)
    other.target = gcs.target
    for _ in range(3):
        other.send(other.heartbeat())
        gcs.send(gcs.heartbeat())
    gcs.collect(0.5)
    stats = sim.stop_and_endpoint_counters()
    assert stats.get("gcs_heartbeat_not_mygcs", 0) == (3 if kind == "ardupilot" else 0)


def test_setup_signing_only_from_sysid_mygcs(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    """A stranger's unsigned SETUP_SIGNING would install its key and lock the operator out:
    refused; the operator's (sysid 255) is taken."""
    sim, gcs = connect(start_sim, mav_peer)
    stranger = mav_peer(sysid=250)
    stranger.target = gcs.target
    key = list(range(32))
    stranger.send(M.MAVLink_setup_signing_message(1, 1, key, 1))
    gcs.collect(0.5)
    assert gcs.wait_for("HEARTBEAT", 2.0) is not None  # still talking to us unsigned
    stats = sim.stop_and_endpoint_counters()
    assert stats["setup_signing_refused"] == 1
    assert stats.get("setup_signing_on", 0) == 0


def test_sysid_enforce_takes_commands_from_sysid_mygcs_only(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    sim, gcs = connect(start_sim, mav_peer, "--param", "SYSID_ENFORCE=1")
    other = mav_peer(sysid=250)
    other.target = gcs.target
    other.send(other.command_long(1, M.MAV_CMD_REQUEST_MESSAGE, 148))
    assert other.wait_for("COMMAND_ACK", 1.0) is None
    gcs.send(gcs.command_long(1, M.MAV_CMD_REQUEST_MESSAGE, 148))
    assert gcs.wait_for("COMMAND_ACK", 2.0) is not None
    stats = sim.stop_and_endpoint_counters()
    assert stats["sysid_enforced"] == 1
