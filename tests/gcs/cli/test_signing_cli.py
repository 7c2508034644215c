"""``delaygcs signing setup|remove|status`` against the real simulator over real UDP on 127.0.0.1.

The CLI provisions an unsigned simulator (``udpout:``, as to a vehicle's
port), after which the simulator refuses unsigned commands and obeys a keyed
client; it rotates and removes the key of a signed simulator (``udpin:``, as a
GCS the vehicle sends to); a wrong current key leaves the vehicle untouched;
bad arguments exit 2. The retry logic is checked sans-I/O: :class:`Provisioner`
against a :class:`~vehicle_sim.endpoint.VehicleEndpoint` on a fake clock, with
SETUP_SIGNING frames dropped on the way.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.cli.main import main
from gcs.link import signing
from gcs.link.provisioning import MAX_SENDS, Provisioner
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig
from vehicle_sim.endpoint import EndpointConfig, VehicleEndpoint
from vehicle_sim.params import ParamStore

M = mavlink2
LOCALHOST = "127.0.0.1"
OLD, NEW, WRONG = "signing-cli-old", "signing-cli-new", "signing-cli-wrong"
STATUS = ("status", "--heartbeats", "1")  # one heartbeat is enough to tell, and short
# MavPeer and SimProcess come from the fixtures of tests/conftest.py
MavPeer = Any
SimProcess = Any


def key_file(tmp_path: Path, passphrase: str) -> str:
    path = tmp_path / f"{passphrase}.key"
    path.write_text(passphrase + "\n")
    return str(path)


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict[str, Any]]:
    """Run ``delaygcs signing ARGS --json`` in-process; (exit status, the JSON result)."""
    code = main(["signing", *args, "--json"])
    out = capsys.readouterr().out
    for secret in (OLD, NEW, WRONG):  # never the passphrase nor the key
        assert secret not in out
        assert signing.key_from_passphrase(secret).hex() not in out
    return code, json.loads(out.strip().splitlines()[-1])


def ack_of_arm(peer: MavPeer, timeout_s: float) -> bool:
    """Whether ``peer`` receives a COMMAND_ACK of ARM within ``timeout_s``."""
    return (
        peer.wait_for(
            "COMMAND_ACK", timeout_s, cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM
        )
        is not None
    )


@pytest.mark.integration
def test_setup_provisions_an_unsigned_sim_over_udpout(
    start_sim: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    gcs = mav_peer()  # where the simulator sends its telemetry: not the CLI
    sim = start_sim("--port", "0", "--gcs", f"{LOCALHOST}:{gcs.port}")
    assert "sim: signing off" in sim.output()
    code, res = cli(
        capsys,
        "setup",
        "--connect",
        f"udpout:{LOCALHOST}:{sim.ports[1]}",
        "--sysid",
        "1",
        "--signing-key-file",
        key_file(tmp_path, NEW),
    )
    key = signing.key_from_passphrase(NEW)
    assert code == 0, res
    assert res["status"] == "confirmed" and res["key_id"] == signing.key_id(key)
    assert 1 <= res["setup_signing_sent"] <= 4
    # the GCS takes the key (pymavlink then drops what does not verify with it) ...
    gcs.target = (LOCALHOST, sim.ports[1])
    signing.configure_outgoing(gcs.mav, key, now_unix_s=time.time())
    gcs.mav.signing.secret_key = key
    # ... an unsigned client is refused: no ACK reaches the GCS ...
    plain = mav_peer()
    plain.target = gcs.target
    plain.send(plain.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert not ack_of_arm(gcs, 1.0)
    # ... and the keyed GCS is obeyed
    gcs.send(gcs.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack_of_arm(gcs, 3.0)
    # over udpout the CLI is answered only once it signs with the vehicle's key
    code, res = cli(
        capsys,
        "remove",
        "--connect",
        f"udpout:{LOCALHOST}:{sim.ports[1]}",
        "--sysid",
        "1",
        "--current-key-file",
        key_file(tmp_path, NEW),
    )
    assert code == 0 and res["status"] == "confirmed", res
    c = sim.stop_and_endpoint_counters()
    assert c["setup_signing_on"] >= 1 and c["sign_unsigned"] >= 1 and c["sign_ok"] >= 1
    assert c["setup_signing_off"] >= 1


@pytest.mark.integration
def test_rotate_status_and_remove_a_signed_sim_over_udpin(
    start_sim: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    udp_port: Callable[[], int],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    old, new = signing.key_from_passphrase(OLD), signing.key_from_passphrase(NEW)
    port = udp_port()  # the simulator sends here; the CLI listens on it
    sim = start_sim(
        "--port", "0", "--gcs", f"{LOCALHOST}:{port}", "--signing-key-file", key_file(tmp_path, OLD)
    )
    link = ("--connect", f"udpin:{LOCALHOST}:{port}", "--sysid", "1")

    code, res = cli(capsys, *STATUS, *link, "--signing-key-file", key_file(tmp_path, OLD))
    assert code == 0 and res["signs"] is True and res["verifies"] is True
    assert res["key_id"] == signing.key_id(old)

    code, res = cli(
        capsys,
        "setup",
        *link,
        "--signing-key-file",
        key_file(tmp_path, NEW),
        "--current-key-file",
        key_file(tmp_path, OLD),
    )
    assert code == 0, res
    assert res["status"] == "confirmed" and res["key_id"] == signing.key_id(new)

    code, res = cli(capsys, *STATUS, *link, "--signing-key-file", key_file(tmp_path, OLD))
    assert code == 0 and res["signs"] is True and res["verifies"] is False
    assert res["verdicts"] == {"bad_signature": res["heartbeats"]}

    # running setup again is a no-op: it already signs with the new key
    code, res = cli(capsys, "setup", *link, "--signing-key-file", key_file(tmp_path, NEW))
    assert code == 0 and res["status"] == "unchanged" and res["setup_signing_sent"] == 0

    code, res = cli(capsys, "remove", *link, "--current-key-file", key_file(tmp_path, NEW))
    assert code == 0, res
    assert res["status"] == "confirmed"

    code, res = cli(capsys, *STATUS, *link)
    assert code == 0 and res["signs"] is False and res["verifies"] is None
    c = sim.stop_and_endpoint_counters()
    assert c["setup_signing_on"] >= 1 and c["setup_signing_off"] >= 1


@pytest.mark.integration
@pytest.mark.parametrize("current", [WRONG, None], ids=["wrong_current_key", "no_current_key"])
def test_a_vehicle_signing_with_another_key_is_left_unchanged(
    start_sim: Callable[..., SimProcess],
    udp_port: Callable[[], int],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    current: str | None,
) -> None:
    port = udp_port()
    sim = start_sim(
        "--port", "0", "--gcs", f"{LOCALHOST}:{port}", "--signing-key-file", key_file(tmp_path, OLD)
    )
    link = ("--connect", f"udpin:{LOCALHOST}:{port}", "--sysid", "1")
    extra = () if current is None else ("--current-key-file", key_file(tmp_path, current))
    code, res = cli(capsys, "setup", *link, "--signing-key-file", key_file(tmp_path, NEW), *extra)
    assert code == 1 and res["status"] == "refused" and res["setup_signing_sent"] == 0
    assert "vehicle unchanged" in res["message"]
    code, res = cli(capsys, "remove", *link, "--current-key-file", key_file(tmp_path, WRONG))
    assert code == 1 and res["status"] == "refused"
    code, res = cli(capsys, *STATUS, *link, "--signing-key-file", key_file(tmp_path, OLD))
    assert code == 0 and res["verifies"] is True  # still the old key
    c = sim.stop_and_endpoint_counters()
    assert c.get("setup_signing_on", 0) == 0 and c.get("setup_signing_off", 0) == 0


@pytest.mark.integration
def test_no_vehicle_times_out_with_exit_1(
    udp_port: Callable[[], int], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, res = cli(
        capsys,
        "setup",
        "--connect",
        f"udpin:{LOCALHOST}:{udp_port()}",
        "--sysid",
        "1",
        "--signing-key-file",
        key_file(tmp_path, NEW),
        "--timeout-s",
        "0.3",
    )
    assert code == 1 and res["status"] == "no_heartbeat"
    assert "no heartbeat from sysid 1" in res["message"]


@pytest.mark.parametrize(
    "case",
    [
        "missing_file",
        "empty_file",
        "spaces",
        "bad_address",
        "bad_sysid",
        "bad_timeout",
        "current_missing",
    ],
)
def test_bad_arguments_exit_2(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = key_file(tmp_path, NEW)
    (tmp_path / "empty.key").write_text("\n")
    (tmp_path / "spaces.key").write_text("two words\n")
    args = {"--connect": f"udpin:{LOCALHOST}:0", "--sysid": "1", "--signing-key-file": good}
    changes = {
        "missing_file": {"--signing-key-file": str(tmp_path / "nope.key")},
        "empty_file": {"--signing-key-file": str(tmp_path / "empty.key")},
        "spaces": {"--signing-key-file": str(tmp_path / "spaces.key")},
        "bad_address": {"--connect": "udpout:localhost"},
        "bad_sysid": {"--sysid": "0"},
        "bad_timeout": {"--timeout-s": "0"},
        "current_missing": {"--current-key-file": str(tmp_path / "nope.key")},
    }
    args.update(changes[case])
    code = main(["signing", "setup", *(x for kv in args.items() for x in kv)])
    out = capsys.readouterr().out
    assert code == 2 and "signing setup: error:" in out
    assert "two words" not in out


# ------------------------------------------------------------------ sans-I/O: retries
T0_UNIX_S = 1_800_000_000.0
DT_S = 0.05


def endpoint(key: bytes | None) -> VehicleEndpoint:
    rng = np.random.default_rng(0)
    ap = Autopilot(AutopilotConfig(role="controlled"), Airframe(), np.zeros(3), rng)
    return VehicleEndpoint(
        config=EndpointConfig(sysid=1),
        autopilot=ap,
        params=ParamStore(None),
        rng=rng,
        signing_key=key,
    )


def fly(machine: Provisioner, ep: VehicleEndpoint, drop_setups: int) -> int:
    """Join ``machine`` and ``ep`` on a fake clock, dropping the first SETUP_SIGNINGs."""
    now, dropped = T0_UNIX_S, 0
    steps = round(DT_S * Airframe().physics_rate_hz)
    uplink = machine.tick(now)
    while machine.outcome is None and now < T0_UNIX_S + 30.0:
        for frame in uplink:
            msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            if msgid == M.MAVLINK_MSG_ID_SETUP_SIGNING and dropped < drop_setups:
                dropped += 1
                continue
            ep.receive(frame, now)
        for _ in range(steps):
            ep.autopilot.step()
        now += DT_S
        uplink = []
        for pkt in ep.poll(now):
            uplink += machine.feed(pkt, rx_time_s=now, peer=(LOCALHOST, 18570))
        uplink += machine.tick(now)
    return dropped


@pytest.mark.parametrize(("vehicle_key", "drop"), [(None, 0), (None, 1), (OLD, 2), (OLD, 0)])
def test_setup_is_resent_until_confirmed(vehicle_key: str | None, drop: int) -> None:
    old, new = signing.key_from_passphrase(OLD), signing.key_from_passphrase(NEW)
    ep = endpoint(None if vehicle_key is None else old)
    machine = Provisioner(
        action="setup",
        sysid=1,
        new_key=new,
        current_key=None if vehicle_key is None else old,
        start_s=T0_UNIX_S,
        timeout_s=6.0,
    )
    assert fly(machine, ep, drop) == drop
    assert machine.outcome is not None and machine.outcome.exit_code == 0
    assert machine.outcome.report["setup_signing_sent"] >= drop + 1
    assert ep.signing_key_id == signing.key_id(new)
    assert ep.counters["setup_signing_on"] == 1


def test_setup_dropped_every_time_times_out_with_the_vehicle_unchanged() -> None:
    ep = endpoint(None)
    machine = Provisioner(
        action="setup",
        sysid=1,
        new_key=signing.key_from_passphrase(NEW),
        current_key=None,
        start_s=T0_UNIX_S,
        timeout_s=5.0,
    )
    assert fly(machine, ep, 100) == MAX_SENDS
    assert machine.outcome is not None and machine.outcome.exit_code == 1
    assert machine.outcome.report["status"] == "timeout"
    assert "did not confirm" in machine.outcome.message
    assert "last heartbeat unsigned" in machine.outcome.message
    assert not ep.signing_enabled


@pytest.mark.parametrize("drop", [0, 2])
def test_remove_is_resent_until_an_unsigned_heartbeat(drop: int) -> None:
    key = signing.key_from_passphrase(OLD)
    ep = endpoint(key)
    machine = Provisioner(
        action="remove", sysid=1, new_key=None, current_key=key, start_s=T0_UNIX_S, timeout_s=6.0
    )
    assert fly(machine, ep, drop) == drop
    assert machine.outcome is not None and machine.outcome.exit_code == 0
    assert not ep.signing_enabled and ep.counters["setup_signing_off"] >= 1
