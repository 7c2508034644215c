"""MAVProxy (PyPI ``MAVProxy``) flies ``delaygcs sim`` as an ArduCopter, scripted through stdin."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.helpers.runs import cli_options, local_addr

pytestmark = [pytest.mark.interop, pytest.mark.integration]

LOCALHOST = "127.0.0.1"
HOME_LAT, HOME_ALT = 47.397742, 488.0
EARTH_RADIUS_M = 6_371_008.8


def _mavproxy() -> str:
    exe = Path(sys.executable).with_name("mavproxy.py")
    if exe.exists():
        return str(exe)
    found = shutil.which("mavproxy.py")
    if found is None:
        pytest.skip("MAVProxy is not installed")
    return found


class MavProxy:
    """mavproxy.py in the foreground, commands written to its stdin, output collected."""

    def __init__(self, master: str, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, _mavproxy(), f"--master={master}", "--nowait"],
            cwd=cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pattern: str, timeout_s: float = 10.0, start: int = 0) -> int:
        """Index of the first output line from ``start`` matching ``pattern``."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i in range(start, len(self.lines)):
                if rx.search(self.lines[i]):
                    return i
            time.sleep(0.05)
        raise AssertionError(f"no {pattern!r} in MAVProxy output:\n" + "\n".join(self.lines))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def last_truth(path: Path) -> dict[str, Any] | None:
    lines = path.read_text().splitlines() if path.exists() else []
    return json.loads(lines[-1]) if lines else None


def test_mavproxy_mode_arm_guided_reposition_and_params(
    start_sim: Callable[..., Any], udp_port: Callable[[], int], tmp_path: Path
) -> None:
    port = udp_port()
    truth = tmp_path / "truth.jsonl"
    start_sim(
        *cli_options(
            port=0,
            gcs=local_addr(port),
            autopilot="ardupilot",
            speedup=2,
            truth=truth,
            uplink_ms=20,
        )
    )
    mp = MavProxy(f"udpin:{LOCALHOST}:{port}", tmp_path)
    try:
        # heartbeat seen and decoded in the ArduCopter encoding
        mp.wait_for(r"online system 1", 20)
        mp.wait_for(r"Mode STABILIZE", 10)
        # parameter download (MAVFTP is refused at once, then PARAM_REQUEST_LIST)
        mp.wait_for(r"Received \d+ parameters", 20)
        i = len(mp.lines)
        mp.send("param show SIM_*")
        mp.wait_for(r"SIM_LAT_UP_MS\s+20(\.0)?\b", 10, start=i)
        for name in ("SIM_LAT_DN_MS", "SIM_JITTER_MS", "SIM_LOSS_UP", "SIM_POS_NOISE"):
            mp.wait_for(rf"{name}\s+", 5, start=i)
        # arm, GUIDED, take off
        i = len(mp.lines)
        mp.send("arm throttle")
        mp.wait_for(r"ARMED", 10, start=i)
        mp.send("mode GUIDED")
        mp.wait_for(r"Mode GUIDED", 10, start=i)
        mp.send("takeoff 10")
        mp.wait_for(r"NAV_TAKEOFF: ACCEPTED", 10, start=i)
        deadline = time.monotonic() + 20
        while (row := last_truth(truth)) is None or row["pos_ned_m"][2] > -9.5:
            assert time.monotonic() < deadline, row
            time.sleep(0.2)
        # 'guided LAT LON ALT': COMMAND_INT MAV_CMD_DO_REPOSITION, altitude above home
        goal = (6.0, 8.0, -12.0)
        lat = HOME_LAT + math.degrees(goal[0] / EARTH_RADIUS_M)
        lon = 8.545594 + math.degrees(goal[1] / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT))))
        i = len(mp.lines)
        mp.send(f"guided {lat:.8f} {lon:.8f} 12")
        mp.wait_for(r"DO_REPOSITION: ACCEPTED", 10, start=i)
        deadline = time.monotonic() + 25
        while (
            math.dist((row := last_truth(truth) or {"pos_ned_m": [0, 0, 0]})["pos_ned_m"], goal)
            > 0.5
        ):
            assert time.monotonic() < deadline, row
            time.sleep(0.2)
        mp.send("exit")
    finally:
        mp.close()


SIGNING_PASSPHRASE = "interop-signing"


def test_mavproxy_with_the_passphrase_controls_a_signed_sim(
    start_sim: Callable[..., Any], udp_port: Callable[[], int], tmp_path: Path
) -> None:
    port = udp_port()
    key_file = tmp_path / "key"
    key_file.write_text(SIGNING_PASSPHRASE)
    sim = start_sim(
        *cli_options(port=0, gcs=local_addr(port), autopilot="ardupilot", signing_key_file=key_file)
    )
    mp = MavProxy(f"udpin:{LOCALHOST}:{port}", tmp_path)
    try:
        # pymavlink without a key reads signed frames without checking them
        mp.wait_for(r"online system 1", 20)
        mp.wait_for(r"Mode STABILIZE", 10)
        # without the key its mode change is refused (no ACK, the mode stays)
        i = len(mp.lines)
        mp.send("mode GUIDED")
        time.sleep(2.0)
        assert not any("Mode GUIDED" in ln for ln in mp.lines[i:]), mp.lines[i:]
        # `signing key PASSPHRASE` (SHA-256 of the passphrase, as our key file)
        mp.send(f"signing key {SIGNING_PASSPHRASE}")
        mp.wait_for(r"Setup signing key", 10, start=i)
        i = len(mp.lines)
        mp.send("mode GUIDED")
        mp.wait_for(r"Mode GUIDED", 10, start=i)
        mp.send("exit")
    finally:
        mp.close()
    c = sim.stop_and_endpoint_counters()
    assert c["sign_unsigned"] >= 1 and c["sign_ok"] >= 1 and c["rx:COMMAND_LONG"] >= 1


def test_mavproxy_signing_setup_provisions_an_unsigned_sim(
    start_sim: Callable[..., Any], udp_port: Callable[[], int], tmp_path: Path
) -> None:
    port = udp_port()
    sim = start_sim(*cli_options(port=0, gcs=local_addr(port), autopilot="ardupilot"))
    mp = MavProxy(f"udpin:{LOCALHOST}:{port}", tmp_path)
    try:
        mp.wait_for(r"online system 1", 20)
        mp.wait_for(r"Mode STABILIZE", 10)
        i = len(mp.lines)
        mp.send(f"signing setup {SIGNING_PASSPHRASE}")
        mp.wait_for(r"Sent secret_key", 10, start=i)
        mp.wait_for(r"Setup signing key", 10, start=i)
        mp.wait_for(r"Signing enabled", 10, start=i)  # the vehicle's STATUSTEXT
        i = len(mp.lines)
        mp.send("mode GUIDED")  # signed now, and MAVProxy checks the vehicle's signatures
        mp.wait_for(r"Mode GUIDED", 10, start=i)
        mp.send("exit")
    finally:
        mp.close()
    c = sim.stop_and_endpoint_counters()
    assert c["setup_signing_on"] == 1 and c["sign_ok"] >= 1
