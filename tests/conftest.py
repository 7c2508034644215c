"""Shared fixtures: free UDP ports on 127.0.0.1, ``delaygcs`` subprocesses, a MAVLink peer.

Everything here uses real sockets bound to 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import json
import re
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ParamSpec, TypeVar

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bench.stack import LOCALHOST, free_port, popen_delaygcs, stop_process
from bench.stack import REPO_ROOT as REPO_ROOT  # the tests import it from here

pytest_plugins = ["tests.helpers.flight", "tests.helpers.ardupilot"]
"""The live tests' ``flight`` fixture and the ArduCopter SITL fixture ``arducopter``."""

P = ParamSpec("P")
T = TypeVar("T")


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    return free_port(socket.SOCK_DGRAM)


def closing_factory(
    make: Callable[P, T], close: Callable[[T], object], *, ignore_errors: bool = False
) -> Iterator[Callable[P, T]]:
    """The body of a factory fixture (``yield from closing_factory(...)``): the test gets
    ``make``, and everything it made is closed at teardown, in order (``ignore_errors``:
    an exception of ``close`` does not stop the others)."""
    made: list[T] = []

    def tracked(*args: P.args, **kwargs: P.kwargs) -> T:
        item = make(*args, **kwargs)
        made.append(item)
        return item

    yield tracked
    for item in made:
        if ignore_errors:
            with contextlib.suppress(Exception):
                close(item)
        else:
            close(item)


@pytest.fixture
def udp_port() -> Callable[[], int]:
    """Factory of free UDP ports on 127.0.0.1."""
    return free_udp_port


class MavPeer:
    """A GCS-like MAVLink 2 peer on a real UDP socket bound to 127.0.0.1 (blocking, for tests).

    Parameters
    ----------
    port : int
        Local port (0: any), where the vehicle under test sends its telemetry.
    sysid, compid : int
        Our identity (255/190 like a GCS).
    """

    def __init__(self, port: int = 0, *, sysid: int = 255, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOCALHOST, port))
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.target: tuple[str, int] | None = None

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any, to: tuple[str, int] | None = None) -> None:
        dest = to or self.target
        assert dest is not None, "no target address"
        self.sock.sendto(self.pack(msg), dest)

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send_raw(self, data: bytes, to: tuple[str, int] | None = None) -> None:
        dest = to or self.target
        assert dest is not None
        self.sock.sendto(data, dest)

    def recv(self, timeout_s: float) -> list[tuple[float, Any]]:
        """Messages received within ``timeout_s`` of one blocking wait, with receive times."""
        self.sock.settimeout(max(timeout_s, 1e-4))
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        t = time.monotonic()
        msgs = self.mav.parse_buffer(data) or []
        return [(t, m) for m in msgs if m.get_type() != "BAD_DATA"]

    def wait_for(
        self,
        mtype: str,
        timeout_s: float = 5.0,
        cond: Callable[[Any], bool] | None = None,
    ) -> tuple[float, Any] | None:
        """First message of type ``mtype`` (satisfying ``cond``) within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            for t, m in self.recv(left):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    return t, m
        return None

    def collect(self, duration_s: float) -> list[tuple[float, Any]]:
        """Everything received during ``duration_s``."""
        out: list[tuple[float, Any]] = []
        deadline = time.monotonic() + duration_s
        while (left := deadline - time.monotonic()) > 0:
            out += self.recv(left)
        return out

    def command_long(self, target: int, command: int, *params: float) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        return mavlink2.MAVLink_command_long_message(target, 1, command, 0, *p)

    def heartbeat(self) -> Any:
        return mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )


@pytest.fixture
def mav_peer() -> Iterator[Callable[..., MavPeer]]:
    """Factory of :class:`MavPeer` objects, closed at teardown."""
    yield from closing_factory(MavPeer, MavPeer.close)


@dataclass
class SimProcess:
    """A running ``delaygcs sim`` (or any delaygcs subcommand) subprocess."""

    proc: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    ports: dict[int, int] = field(default_factory=dict)
    """sysid -> local UDP port, from the start-up lines."""

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM and wait; returns the exit code (kills on timeout)."""
        return stop_process(self.proc, timeout_s)

    def output(self) -> str:
        """All stdout lines read so far (complete after :meth:`stop`)."""
        return "\n".join(self.lines)

    def stop_and_endpoint_counters(self) -> dict[str, int]:
        """Stop a ``delaygcs sim`` and return its first vehicle's endpoint counters.

        They come from the ``sim_stats`` JSON line the simulator prints on exit.
        """
        assert self.stop() == 0
        time.sleep(0.2)
        for line in reversed(self.lines):
            if line.startswith("{") and "sim_stats" in line:
                return dict(json.loads(line)["sim_stats"][0]["endpoint"])
        raise AssertionError("no stats line in:\n" + self.output())


_PORT_LINE = re.compile(r"sim: sysid=(\d+) .*udp=[\d.]+:(\d+)")


def _start_delaygcs(args: list[str], ready: str, timeout_s: float) -> SimProcess:
    proc = popen_delaygcs(args)
    sp = SimProcess(proc)
    got_ready = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            line = line.rstrip("\n")
            sp.lines.append(line)
            m = _PORT_LINE.search(line)
            if m:
                sp.ports[int(m.group(1))] = int(m.group(2))
            if ready in line:
                got_ready.set()

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    if not got_ready.wait(timeout_s):
        sp.stop()
        t.join(2)
        raise RuntimeError(f"delaygcs {args[0]} did not start:\n" + sp.output())
    sp.reader = t  # type: ignore[attr-defined]
    return sp


@pytest.fixture
def start_sim() -> Iterator[Callable[..., SimProcess]]:
    """Factory: ``start_sim("--port", "0", ...)`` runs ``delaygcs sim`` and waits for ``ready``.

    Every process is stopped (SIGTERM, then kill) at teardown.
    """

    def start(*args: str, timeout_s: float = 30.0) -> SimProcess:
        return _start_delaygcs(["sim", "--bind", LOCALHOST, *args], "sim: ready", timeout_s)

    yield from closing_factory(start, SimProcess.stop, ignore_errors=True)


@pytest.fixture
def start_proxy() -> Iterator[Callable[..., SimProcess]]:
    """Factory: runs ``delaygcs proxy ARGS`` and waits for its start-up line."""

    def start(*args: str, timeout_s: float = 20.0) -> SimProcess:
        return _start_delaygcs(["proxy", *args], "proxy: listen=", timeout_s)

    yield from closing_factory(start, SimProcess.stop, ignore_errors=True)


class DelaygcsProcess:
    """A delaygcs subprocess whose stdout lines are collected by a thread."""

    def __init__(self, args: list[str]) -> None:
        self.proc = popen_delaygcs(args)
        self.lines: list[str] = []
        self._seen = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._seen:
                self.lines.append(line.rstrip("\n"))
                self._seen.notify_all()
        with self._seen:
            self._seen.notify_all()

    def wait_line(self, text: str, timeout_s: float) -> bool:
        with self._seen:
            return self._seen.wait_for(
                lambda: any(text in ln for ln in self.lines) or self.proc.poll() is not None,
                timeout_s,
            ) and any(text in ln for ln in self.lines)

    def stop(self) -> None:
        stop_process(self.proc)
        self._thread.join(5)


@pytest.fixture
def delaygcs() -> Iterator[Callable[..., DelaygcsProcess]]:
    """Factory of delaygcs subprocesses, terminated (then killed) at teardown."""

    def start(*args: str) -> DelaygcsProcess:
        return DelaygcsProcess(list(args))

    yield from closing_factory(start, DelaygcsProcess.stop, ignore_errors=True)
