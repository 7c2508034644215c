"""``MissionRunner`` with a signing key, over real UDP on 127.0.0.1.

The vehicle is a plain pymavlink socket (the outside world for the GCS codec)
that signs its frames with the right key, a wrong key, or not at all, and
checks with :class:`gcs.link.signing.SignatureVerifier` what the GCS sends it.
A vehicle the GCS cannot authenticate is never heard (the setup times out
waiting for its heartbeat, the rejections are counted) and gets nothing back:
no route is learned from its frames.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import time
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home
from gcs.link import signing
from gcs.link.signing import SignatureVerifier
from gcs.link.transport import Datagram, LinkSet
from gcs.live.runner import MissionRunner
from tests.conftest import free_udp_port
from tests.helpers.link import each_unauthenticated_sender, pack_next
from tests.helpers.runs import LiveFlight, cli_options, local_addr, runner_config
from vehicle_sim.telemetry import home_position_message

pytestmark = pytest.mark.integration

HOST = "127.0.0.1"
KEY = signing.key_from_passphrase("runner-key")
OTHER = signing.key_from_passphrase("someone-else")


class SignedVehicle:
    """sysid 1 on a UDP socket: PX4 heartbeat + LOCAL_POSITION_NED at 20 Hz, ACKs commands.

    Frames are signed with ``key`` (None: unsigned). What arrives is checked
    against :data:`KEY`; commands are acknowledged only if they verify.
    """

    def __init__(self, key: bytes | None, gcs_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.setblocking(False)
        self.gcs = (HOST, gcs_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:
            signing.configure_outgoing(self.mav, key, now_unix_s=time.time())
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.verifier = SignatureVerifier(KEY)
        self.received: list[tuple[str, str, Any]] = []  # (verdict, type, message)
        self.arm_seen = asyncio.Event()

    def _send(self, msg: Any) -> None:
        if self.mav.signing.sign_outgoing:
            signing.advance_outgoing(self.mav, time.time())
        self.sock.sendto(pack_next(self.mav, msg), self.gcs)

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        t_ms = 1000
        while True:
            self._send(
                self.mav.heartbeat_encode(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 1, 0, 3
                )
            )
            self._send(self.mav.local_position_ned_encode(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            self._send(home_position_message(Home()))  # where its local frame is, as vehicles say
            t_ms += 50
            with contextlib.suppress(TimeoutError):
                data = await asyncio.wait_for(loop.sock_recv(self.sock, 65535), 0.05)
                self._on_datagram(data)

    def _on_datagram(self, data: bytes) -> None:
        for msg in self.parser.parse_buffer(data) or []:
            verdict = self.verifier.check(bytes(msg.get_msgbuf()), time.time())
            self.received.append((verdict, msg.get_type(), msg))
            if verdict == "ok" and msg.get_type() == "COMMAND_LONG":
                if msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.arm_seen.set()
                self._send(self.mav.command_ack_encode(msg.command, mavlink2.MAV_RESULT_ACCEPTED))

    def close(self) -> None:
        self.sock.close()


def _runner(port: int) -> MissionRunner:
    cfg = runner_config(port, heartbeat_wait_s=1.5, ack_timeout_s=0.2, timeout_s=20.0)
    return MissionRunner(cfg, signing_key=KEY)


@each_unauthenticated_sender(OTHER, unsigned="unsigned", bad_signature="bad_signature")
def test_gcs_with_a_key_never_hears_an_unauthenticated_vehicle(
    sender_key: bytes | None, reason: str
) -> None:
    async def main() -> None:
        port = free_udp_port()
        runner = _runner(port)
        vehicle = SignedVehicle(sender_key, port)
        task = asyncio.create_task(vehicle.run())
        try:
            summary = await asyncio.wait_for(runner.run(), 30.0)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            vehicle.close()
        assert summary.status == "setup_failed"
        assert "heartbeats of the controlled vehicle" in summary.reason
        assert runner.tracker.sysids() == []  # no state from its telemetry
        status = runner.codec.signing_status(1)
        assert status.rejected[reason] >= 2 and status.frames_verified == 0
        assert not status.vehicle_signed
        assert set(runner.codec.rejected_by_sysid(1)) == {reason}
        assert vehicle.received == []  # no route was learned: it got nothing back

    asyncio.run(main())


def test_gcs_and_vehicle_with_the_same_key_talk_signed() -> None:
    async def main() -> None:
        port = free_udp_port()
        runner = _runner(port)
        vehicle = SignedVehicle(KEY, port)
        task = asyncio.create_task(vehicle.run())
        flight = asyncio.create_task(runner.run())
        try:
            await asyncio.wait_for(vehicle.arm_seen.wait(), 20.0)
            runner.stop()
            summary = await asyncio.wait_for(flight, 20.0)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            vehicle.close()
        assert summary.status == "setup_failed" and "stopped" in summary.reason
        kinds = {t for _, t, _ in vehicle.received}
        assert {"HEARTBEAT", "COMMAND_LONG"} <= kinds
        assert {v for v, _, _ in vehicle.received} == {"ok"}  # every frame signed with KEY
        status = runner.codec.signing_status(1)
        assert status.vehicle_signed and status.frames_verified > 10
        assert status.key_id == signing.key_id(KEY)
        assert sum(status.rejected.values()) == 0

    asyncio.run(main())


def test_a_foreign_sender_cannot_steal_the_vehicles_route() -> None:
    """The runner's links (LinkSet with the key) answer sysid 1 where its signed frames come from.

    A foreign process claiming sysid 1 -- unsigned, with another key, or replaying a
    captured signed frame -- does not redirect the commands to itself.
    """

    async def main() -> None:
        port = free_udp_port()
        got: list[Datagram] = []
        links = LinkSet((f"udpin:{HOST}:{port}",), on_datagram=got.append, signing_key=KEY)
        await links.start()
        vehicle = SignedVehicle(KEY, port)
        foreigners = [SignedVehicle(None, port), SignedVehicle(OTHER, port)]
        replayer = SignedVehicle(None, port)
        try:
            hb = vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3)
            captured = bytes(hb.pack(vehicle.mav))
            vehicle.sock.sendto(captured, vehicle.gcs)
            for f in foreigners:
                f.sock.sendto(bytes(hb.pack(f.mav)), f.gcs)
            replayer.sock.sendto(captured, replayer.gcs)
            deadline = time.monotonic() + 5.0
            while len(got) < 4 and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
            assert len(got) == 4
            assert links.routes()[1][1] == vehicle.sock.getsockname()
            assert links.send(1, b"for the vehicle")
            loop = asyncio.get_running_loop()
            assert await asyncio.wait_for(loop.sock_recv(vehicle.sock, 100), 5.0) == (
                b"for the vehicle"
            )
            for s in (*foreigners, replayer):
                with pytest.raises(BlockingIOError):
                    s.sock.recv(100)
        finally:
            for s in (vehicle, *foreigners, replayer):
                s.close()
            links.close()

    asyncio.run(main())


@pytest.mark.slow
def test_signed_tracking_mission_with_the_real_simulator_completes(flight: LiveFlight) -> None:
    """``delaygcs run`` and ``delaygcs sim`` with the same key file fly a short mission."""
    key_file = flight.dir / "signing.key"
    key_file.write_text("e2e-signing-passphrase\n")
    run = flight.delaygcs(
        "run",
        "tracking",
        "--listen",
        f"udpin:{HOST}:{flight.gcs_port}",
        "--controlled",
        "1",
        "--intruder",
        "2",
        "--duration-s",
        "4",
        "--timeout-s",
        "50",
        "--log-dir",
        str(flight.log_dir),
        "--signing-key-file",
        str(key_file),
        "--json",
    )
    flight.start_sim(
        *cli_options(
            vehicles="controlled,intruder",
            sysid=1,
            port=0,
            gcs=local_addr(flight.gcs_port),
            signing_key_file=key_file,
        )
    )
    run.proc.wait(timeout=60)
    run.stop()
    assert run.proc.returncode == 0, "\n".join(run.lines)
    summary = json.loads(run.lines[-1])
    assert summary["status"] == "completed" and summary["steps"] > 20, summary
    # every frame in the mission's tlog, both directions, is signed
    tlog = mavutil.mavlink_connection(str(flight.log_dir / "mission.tlog"))
    signed: dict[int, set[bool]] = {}
    while (msg := tlog.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            signed.setdefault(msg.get_srcSystem(), set()).add(
                signing.is_signed(bytes(msg.get_msgbuf()))
            )
    tlog.close()
    assert signed == {1: {True}, 2: {True}, 255: {True}}
