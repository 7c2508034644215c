"""MAVLink 2 signing on the vehicle side: ``delaygcs sim --signing-key-file`` over real UDP.

A keyed pymavlink GCS commands a signed simulator and gets signed telemetry;
unsigned, wrong-key and replayed commands are refused and counted; a foreign
process sending to the same port cannot arm, switch or move the vehicle; an
unsigned simulator is provisioned with SETUP_SIGNING as MAVProxy's ``signing
setup`` does it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import signing
from gcs.link.framing import split_frames
from tests.helpers.link import each_unauthenticated_sender
from tests.helpers.runs import cli_options, local_addr, proxy_args, proxy_stats

M = mavlink2
LOCALHOST = "127.0.0.1"
PASSPHRASE = "sim-signing-test"
KEY = signing.key_from_passphrase(PASSPHRASE)
WRONG_KEY = signing.key_from_passphrase("not-the-key")
PX4_LAND = (4 << 16) | (6 << 24)
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
# MavPeer and SimProcess come from the fixtures of tests/conftest.py
MavPeer = Any
SimProcess = Any
pytestmark = pytest.mark.integration


def keyed(peer: MavPeer, key: bytes | None) -> MavPeer:
    """Make ``peer`` sign what it sends with ``key`` and accept only telemetry signed with it."""
    signing.configure_outgoing(peer.mav, key, now_unix_s=time.time())
    peer.mav.signing.secret_key = key  # pymavlink then drops unsigned/wrong-key input
    return peer


def signed_sim(
    start_sim: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    tmp_path: Path,
    *args: str,
) -> tuple[SimProcess, MavPeer]:
    key_file = tmp_path / "signing.key"
    key_file.write_text(PASSPHRASE + "\n")
    peer = keyed(mav_peer(), KEY)
    sim = start_sim(
        "--port",
        "0",
        "--gcs",
        f"{LOCALHOST}:{peer.port}",
        "--signing-key-file",
        str(key_file),
        *args,
    )
    assert f"sim: signing key_id={signing.key_id(KEY)}" in sim.output()
    assert PASSPHRASE not in sim.output() and KEY.hex() not in sim.output()
    peer.target = (LOCALHOST, sim.ports[1])
    assert peer.wait_for("HEARTBEAT", 10.0) is not None  # verified with the key
    return sim, peer


def raw_frames(peer: MavPeer, duration_s: float) -> list[bytes]:
    """Every frame received during ``duration_s``, unparsed."""
    out: list[bytes] = []
    deadline = time.monotonic() + duration_s
    while (left := deadline - time.monotonic()) > 0:
        peer.sock.settimeout(left)
        try:
            data, _ = peer.sock.recvfrom(65535)
        except TimeoutError:
            break
        out += [data[a:b] for a, b, is_frame in split_frames(data)[0] if is_frame]
    return out


def heartbeats(peer: MavPeer, duration_s: float) -> list[Any]:
    return [
        m
        for _t, m in peer.collect(duration_s)
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
    ]


def command(peer: MavPeer, cmd: int, *params: float) -> Any:
    return peer.command_long(1, cmd, *params)


def ack(peer: MavPeer, cmd: int, timeout_s: float = 3.0) -> int | None:
    got = peer.wait_for("COMMAND_ACK", timeout_s, cond=lambda m: m.command == cmd)
    return None if got is None else int(got[1].result)


def test_keyed_gcs_commands_a_signed_sim_and_gets_signed_telemetry(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], tmp_path: Path
) -> None:
    sim, peer = signed_sim(start_sim, mav_peer, tmp_path)
    frames = raw_frames(peer, 0.5)
    assert len(frames) > 20
    verifier = signing.SignatureVerifier(KEY)
    assert {verifier.check(f, time.time()) for f in frames} == {"ok"}
    peer.send(command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    assert peer.wait_for("HEARTBEAT", 3.0, cond=lambda m: m.base_mode & ARMED) is not None
    c = sim.stop_and_endpoint_counters()
    assert c["sign_ok"] >= 1 and c.get("sign_unsigned", 0) == 0


@each_unauthenticated_sender(
    WRONG_KEY, unsigned="sign_unsigned", bad_signature="sign_bad_signature"
)
def test_unsigned_and_wrong_key_commands_are_refused_and_counted(
    start_sim: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    tmp_path: Path,
    sender_key: bytes | None,
    reason: str,
) -> None:
    sim, peer = signed_sim(start_sim, mav_peer, tmp_path)
    # the same GCS socket (so replies would reach it), but not the key
    signing.configure_outgoing(peer.mav, sender_key, now_unix_s=time.time())
    n = 0
    for msg in (
        command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        M.MAVLink_set_mode_message(1, 1, 6 << 16),
        command(peer, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 510.0),
    ):
        for _ in range(3):
            peer.send(msg)
            n += 1
    peer.mav.signing.secret_key = None  # now see whatever arrives, signed or not
    got = peer.collect(1.5)
    assert not [m for _t, m in got if m.get_type() == "COMMAND_ACK"]
    hbs = [m for _t, m in got if m.get_type() == "HEARTBEAT"]
    assert hbs and not any(m.base_mode & ARMED for m in hbs)
    c = sim.stop_and_endpoint_counters()
    assert c[reason] == n and c.get("sign_ok", 0) == 0
    assert not any(k in c for k in ("rx:COMMAND_LONG", "rx:SET_MODE"))


def test_replayed_signed_command_is_refused(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], tmp_path: Path
) -> None:
    sim, peer = signed_sim(start_sim, mav_peer, tmp_path)
    arm = peer.pack(command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))  # captured on the wire
    peer.send_raw(arm)
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    peer.send(command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    # an attacker re-sends the captured arm command verbatim, also from its own socket
    foreign = mav_peer()
    for _ in range(3):
        peer.send_raw(arm)
        foreign.send_raw(arm, peer.target)
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) is None
    hbs = heartbeats(peer, 1.2)
    assert hbs and not any(m.base_mode & ARMED for m in hbs)
    c = sim.stop_and_endpoint_counters()
    assert c["sign_replay"] == 6 and c["rx:COMMAND_LONG"] == 2


FOREIGN = r"""
import json, socket, sys, time
from pymavlink.dialects.v20 import common as M
from gcs.link import signing

port, wrong_key, duration = int(sys.argv[1]), bytes.fromhex(sys.argv[2]), float(sys.argv[3])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.setblocking(False)
plain = M.MAVLink(None, srcSystem=255, srcComponent=190)  # poses as the GCS
wrong = M.MAVLink(None, srcSystem=255, srcComponent=190)
signing.configure_outgoing(wrong, wrong_key, now_unix_s=time.time())
msgs = [
    M.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),  # force disarm
    M.MAVLink_command_long_message(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0),  # land
    M.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0),  # DO_SET_MODE land
    M.MAVLink_set_mode_message(1, 1, 6 << 16),  # offboard
    M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, 0x0DF8, 50.0, 50.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0),
    M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
]
sent = received = 0
end = time.monotonic() + duration
while time.monotonic() < end:
    for mav in (plain, wrong):
        for m in msgs:
            sock.sendto(bytes(m.pack(mav)), ("127.0.0.1", port))
            sent += 1
    try:
        while sock.recv(65535):
            received += 1
    except BlockingIOError:
        pass
    time.sleep(0.02)
print(json.dumps({"sent": sent, "received": received}))
"""


def test_foreign_process_on_the_same_port_cannot_command_the_vehicle(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], tmp_path: Path
) -> None:
    sim, peer = signed_sim(start_sim, mav_peer, tmp_path, "--speedup", "2")
    peer.send(command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    peer.send(command(peer, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 488.0 + 5.0))
    assert ack(peer, M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
    foreign = subprocess.Popen(
        [sys.executable, "-c", FOREIGN, str(sim.ports[1]), WRONG_KEY.hex(), "2.0"],
        cwd=Path(__file__).resolve().parents[2],
        stdout=subprocess.PIPE,
        text=True,
    )
    # while the barrage lasts the keyed GCS keeps the vehicle: armed, never landing,
    # still above its start point, heartbeats it can verify
    seen: list[Any] = []
    positions: list[Any] = []
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        peer.send(peer.heartbeat())
        for _t, m in peer.collect(0.25):
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                seen.append(m)
            elif m.get_type() == "LOCAL_POSITION_NED":
                positions.append(m)
    out, _ = foreign.communicate(timeout=10)
    report = json.loads(out)
    assert report["sent"] > 100 and report["received"] == 0  # no replies, no telemetry
    assert seen and all(m.base_mode & ARMED for m in seen)
    assert not any(m.custom_mode == PX4_LAND for m in seen)
    assert positions and all(
        abs(p.x - positions[0].x) < 1.0 and abs(p.y - positions[0].y) < 1.0 for p in positions
    )
    # and it still obeys its own GCS
    peer.send(command(peer, M.MAV_CMD_NAV_LAND))
    assert ack(peer, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    assert peer.wait_for("HEARTBEAT", 3.0, cond=lambda m: m.custom_mode == PX4_LAND)
    c = sim.stop_and_endpoint_counters()
    assert c["sign_unsigned"] >= report["sent"] // 2 - 6
    assert c["sign_bad_signature"] >= report["sent"] // 2 - 6
    assert c["rx:COMMAND_LONG"] == 3  # arm, takeoff, land: all from the keyed GCS


def test_setup_signing_provisions_an_unsigned_sim(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    peer = mav_peer()
    sim = start_sim("--port", "0", "--gcs", f"{LOCALHOST}:{peer.port}")
    assert "sim: signing off" in sim.output()
    peer.target = (LOCALHOST, sim.ports[1])
    assert peer.wait_for("HEARTBEAT", 10.0) is not None
    # exactly MAVProxy's cmd_signing_setup: key bytes as a list, the clock's timestamp,
    # sent unsigned; then cmd_signing_key signs the link with the same key
    peer.send(
        M.MAVLink_setup_signing_message(1, 1, list(KEY), signing.signing_timestamp(time.time()))
    )
    keyed(peer, KEY)
    raw_frames(peer, 0.3)  # drain what was on its way before the key was set
    frames = raw_frames(peer, 0.5)
    assert frames and all(signing.is_signed(f) for f in frames)
    plain = mav_peer()
    plain.target = peer.target
    plain.send(command(plain, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) is None
    peer.send(command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    c = sim.stop_and_endpoint_counters()
    assert c["setup_signing_on"] == 1 and c["sign_unsigned"] == 1 and c["sign_ok"] >= 1


def test_delaygcs_proxy_forwards_a_signed_link_and_reports_it_signed(
    start_sim: Callable[..., SimProcess],
    start_proxy: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    udp_port: Callable[[], int],
    tmp_path: Path,
) -> None:
    key_file = tmp_path / "signing.key"
    key_file.write_text(PASSPHRASE)
    peer = keyed(mav_peer(), KEY)
    listen, vehicle_port, gcs_side = udp_port(), udp_port(), udp_port()
    proxy = start_proxy(
        *proxy_args(
            listen, peer.port, vehicle_port, gcs_side, uplink_ms=30, signing_key_file=key_file
        )
    )
    assert f"signing_audit={signing.key_id(KEY)}" in proxy.output()
    start_sim(*cli_options(port=vehicle_port, gcs=local_addr(listen), signing_key_file=key_file))
    peer.target = (LOCALHOST, gcs_side)
    assert peer.wait_for("HEARTBEAT", 10.0) is not None  # still verifies: bytes untouched
    peer.send(command(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    plain = mav_peer()
    plain.send(command(plain, M.MAV_CMD_COMPONENT_ARM_DISARM, 0), (LOCALHOST, gcs_side))
    time.sleep(0.2)
    audit = proxy_stats(proxy)["signing"]
    assert audit["downlink"]["signed_ok"] > 10 and set(audit["downlink"]) == {"signed_ok"}
    assert audit["uplink"]["signed_ok"] >= 1 and audit["uplink"]["unsigned"] == 1
