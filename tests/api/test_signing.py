"""MAVLink 2 signing in the service: ``GET /vehicles`` status, rejections, forwarding, CLI.

Real sockets on 127.0.0.1 and a real uvicorn server; the vehicles and ground
stations are plain pymavlink sockets that sign (or not) what they send.
"""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from api.service import GcsService
from api.settings import Settings
from api.store import MissionStore
from gcs.link import signing
from gcs.link.tracker import TrackerConfig
from tests.api.conftest import LiveServer, wait_until
from tests.conftest import REPO_ROOT, free_udp_port

pytestmark = pytest.mark.integration

HOST = "127.0.0.1"
PASSPHRASE = "api-signing-key"
KEY = signing.key_from_passphrase(PASSPHRASE)
OTHER = signing.key_from_passphrase("not-the-key")


class Peer:
    """A UDP socket speaking MAVLink as ``sysid``/``compid``, signing with ``key`` (or not)."""

    def __init__(self, key: bytes | None, *, sysid: int = 1, compid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            signing.configure_outgoing(self.mav, key, now_unix_s=time.time())

    def pack(self, msg: Any) -> bytes:
        if self.mav.signing.sign_outgoing:
            signing.advance_outgoing(self.mav, time.time())
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def heartbeat(self, mav_type: int = mavlink2.MAV_TYPE_QUADROTOR) -> bytes:
        ap = mavlink2.MAV_AUTOPILOT_INVALID if mav_type == mavlink2.MAV_TYPE_GCS else 12
        return self.pack(self.mav.heartbeat_encode(mav_type, ap, 0, 0, 3))

    def position(self, t_ms: int, pos: tuple[float, float, float]) -> bytes:
        return self.pack(self.mav.local_position_ned_encode(t_ms, *pos, 0.0, 0.0, 0.0))

    def drain(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(65535))
            except BlockingIOError:
                return out

    def close(self) -> None:
        self.sock.close()


def _key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(PASSPHRASE + "\n")
    return path


def _vehicle(server: LiveServer, sysid: int) -> dict[str, Any] | None:
    with server.client() as c:
        return next((v for v in c.get("/vehicles").json() if v["sysid"] == sysid), None)


def test_vehicles_show_signing_and_every_rejection_keeps_the_state(
    tmp_path: Path, live_server: Callable[..., LiveServer]
) -> None:
    port = free_udp_port()
    server = live_server(listen=f"udpin:{HOST}:{port}", signing_key_file=_key_file(tmp_path))
    gcs = (HOST, port)
    vehicle, wrong, plain = Peer(KEY), Peer(OTHER), Peer(None)
    jump_ms = TrackerConfig().reboot_jump_ms
    try:
        heartbeat = vehicle.heartbeat()  # packed first: timestamps grow along the datagram
        captured = vehicle.position(1000, (1.0, 1.0, -10.0))
        vehicle.sock.sendto(heartbeat + captured, gcs)
        v = wait_until(
            lambda: (x := _vehicle(server, 1)) is not None and x["pos_ned_m"] is not None and x,
            10,
            "the signed vehicle on /vehicles",
        )
        assert v["pos_ned_m"] == [1.0, 1.0, -10.0]
        assert v["signing"] == {
            "enabled": True,
            "key_id": signing.key_id(KEY),
            "vehicle_signed": True,
            "last_frame_signed": True,
            "frames_verified": 2,
            "rejected": {"unsigned": 0, "bad_signature": 0, "replay": 0, "stale_timestamp": 0},
        }

        def rejected(reason: str, n: int) -> dict[str, Any]:
            return wait_until(
                lambda: (x := _vehicle(server, 1)) and x["signing"]["rejected"][reason] == n and x,
                10,
                f"{n} {reason} on /vehicles",
            )

        # (a) unsigned telemetry, also from a second, never-signed system in the same datagram
        other_sys = Peer(None, sysid=2)
        plain.sock.sendto(other_sys.heartbeat() + plain.position(2000, (9.0, 9.0, -9.0)), gcs)
        v = rejected("unsigned", 1)
        assert v["pos_ned_m"] == [1.0, 1.0, -10.0] and v["signing"]["vehicle_signed"]
        assert _vehicle(server, 2) is None  # an unsigned system never appears
        # (b) the right sysid signed with another key
        wrong.sock.sendto(wrong.position(3000, (9.0, 9.0, -9.0)), gcs)
        assert rejected("bad_signature", 1)["pos_ned_m"] == [1.0, 1.0, -10.0]
        # (c) a captured frame replayed after newer ones: the tracker alone would take it
        # (a time_boot_ms this far back reads as a reboot)
        vehicle.sock.sendto(vehicle.position(1000 + jump_ms + 5000, (7.0, 7.0, -10.0)), gcs)
        wait_until(
            lambda: (x := _vehicle(server, 1)) and x["pos_ned_m"] == [7.0, 7.0, -10.0],
            10,
            "the newer signed position",
        )
        vehicle.sock.sendto(captured, gcs)
        v = rejected("replay", 1)
        assert v["pos_ned_m"] == [7.0, 7.0, -10.0]
        assert v["signing"]["frames_verified"] == 3
        assert v["signing"]["rejected"] == {
            "unsigned": 1,
            "bad_signature": 1,
            "replay": 1,
            "stale_timestamp": 0,
        }
        with server.client() as c:
            assert PASSPHRASE not in c.get("/vehicles").text
            assert KEY.hex() not in c.get("/vehicles").text
    finally:
        for p in (vehicle, wrong, plain):
            p.close()


def test_vehicles_without_a_key_show_signing_off(live_server: Callable[..., LiveServer]) -> None:
    port = free_udp_port()
    server = live_server(listen=f"udpin:{HOST}:{port}")
    vehicle = Peer(OTHER)  # signs, but the GCS has no key: accepted, flagged unverified
    try:
        vehicle.sock.sendto(vehicle.heartbeat(), (HOST, port))
        v = wait_until(lambda: _vehicle(server, 1), 10, "the vehicle on /vehicles")
        assert v["signing"]["enabled"] is False and v["signing"]["key_id"] is None
        assert v["signing"]["vehicle_signed"] is False
        assert v["signing"]["last_frame_signed"] is True
    finally:
        vehicle.close()


def _messages(datagrams: list[bytes], sysid: int, mtype: str) -> list[Any]:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return [
        m
        for d in datagrams
        for m in mav.parse_buffer(d) or []
        if m.get_type() == mtype and m.get_srcSystem() == sysid
    ]


def test_forwarding_with_signing_relays_only_verified_frames(tmp_path: Path) -> None:
    """A foreign process on the service's port cannot command the vehicle through it."""

    async def until(cond: Callable[[], bool], what: str, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            await asyncio.sleep(0.01)

    async def main() -> None:
        port = free_udp_port()
        settings = Settings(
            listen=f"udpin:{HOST}:{port}",
            data_dir=tmp_path,
            signing_key_file=_key_file(tmp_path),
            forward_learn=True,
        )
        service = GcsService(settings, MissionStore(tmp_path / "m.sqlite3"))
        await service.start()
        gcs = (HOST, port)
        vehicle = Peer(KEY)
        mavproxy = Peer(KEY, sysid=254, compid=230)  # a MAVProxy given the passphrase
        foreign = Peer(None, sysid=254, compid=230)  # the same, without it
        forged = Peer(OTHER, sysid=254, compid=230)
        try:
            vehicle.sock.sendto(vehicle.heartbeat(), gcs)
            await until(lambda: 1 in service.links.routes(), "the vehicle's route")
            arm = mavlink2.MAVLink(None).command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            for p in (foreign, forged):
                p.sock.sendto(p.heartbeat(mavlink2.MAV_TYPE_GCS) + p.pack(arm), gcs)
            heartbeat = mavproxy.heartbeat(mavlink2.MAV_TYPE_GCS)
            signed_arm = mavproxy.pack(arm)  # packed after: its timestamp is the newer one
            mavproxy.sock.sendto(heartbeat + signed_arm, gcs)
            # the service handles datagrams in order and its socket sends in order: once
            # the last one sent (MAVProxy's) is relayed, anything relayed before is here too
            got: list[bytes] = []

            def arrived(buf: list[bytes], peer: Peer, sysid: int, mtype: str, n: int) -> bool:
                buf.extend(peer.drain())
                return len(_messages(buf, sysid, mtype)) >= n

            await until(
                lambda: arrived(got, vehicle, 254, "COMMAND_LONG", 1),
                "MAVProxy's command at the vehicle",
            )
            cmds = _messages(got, 254, "COMMAND_LONG")
            assert [bytes(m.get_msgbuf()) for m in cmds] == [signed_arm]  # untouched
            # the vehicle's telemetry goes to MAVProxy only; two heartbeats, so that the
            # relay loop of the first has run to its end when the second arrives
            vehicle.sock.sendto(vehicle.heartbeat(), gcs)
            vehicle.sock.sendto(vehicle.heartbeat(), gcs)
            to_mavproxy: list[bytes] = []
            await until(
                lambda: arrived(to_mavproxy, mavproxy, 1, "HEARTBEAT", 2),
                "the vehicle's heartbeats at MAVProxy",
            )
            assert foreign.drain() == [] and forged.drain() == []  # nothing at all for them
            assert service.forwarder.counters.dropped_unverified == 4
            assert service.codec.peer_stats(foreign.sock.getsockname()).rejected == {"unsigned": 2}
            assert service.codec.peer_stats(forged.sock.getsockname()).rejected == {
                "bad_signature": 2
            }
        finally:
            for p in (vehicle, mavproxy, foreign, forged):
                p.close()
            await service.close()

    asyncio.run(main())


def _delaygcs(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **env},
    )


@pytest.mark.parametrize(
    ("args", "env", "message"),
    [
        (["serve", "--signing-key-file", "/nonexistent/key"], {}, "/nonexistent/key"),
        (["serve"], {"DELAYGCS_SIGNING_KEY": "two secret-words"}, "DELAYGCS_SIGNING_KEY"),
        (["serve"], {"DELAYGCS_SIGNING_KEY_FILE": "/nonexistent/key"}, "/nonexistent/key"),
        (["run", "avoidance", "--signing-key-file", "/nonexistent/key"], {}, "/nonexistent/key"),
        (
            ["run", "avoidance"],
            {"DELAYGCS_SIGNING_KEY": "two secret-words"},
            "DELAYGCS_SIGNING_KEY",
        ),
    ],
)
def test_a_bad_key_is_a_clear_error_that_does_not_echo_it(
    args: list[str], env: dict[str, str], message: str, tmp_path: Path
) -> None:
    env = {"DELAYGCS_SIGNING_KEY": "", "DELAYGCS_SIGNING_KEY_FILE": "", **env}
    out = _delaygcs([*args, *(["--data-dir", str(tmp_path)] if args[0] == "serve" else [])], env)
    assert out.returncode == 2, out.stdout + out.stderr
    text = out.stdout + out.stderr
    assert "error" in text and message in text
    assert "secret-words" not in text
    assert "Traceback" not in text


def test_settings_take_the_key_from_a_file_or_the_passphrase_and_never_show_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DELAYGCS_SIGNING_KEY_FILE", raising=False)
    monkeypatch.setenv("DELAYGCS_SIGNING_KEY", PASSPHRASE)
    from_env = Settings()
    assert from_env.signing_secret() == KEY
    assert PASSPHRASE not in repr(from_env) and PASSPHRASE not in str(from_env.model_dump())
    monkeypatch.setenv("DELAYGCS_SIGNING_KEY", "")  # exported but empty: signing off
    assert Settings().signing_secret() is None
    monkeypatch.setenv("DELAYGCS_SIGNING_KEY_FILE", "")
    assert Settings().signing_secret() is None
    monkeypatch.setenv("DELAYGCS_SIGNING_KEY_FILE", str(_key_file(tmp_path)))
    monkeypatch.setenv("DELAYGCS_SIGNING_KEY", "ignored-when-a-file-is-given")
    assert Settings().signing_secret() == KEY
