"""Links by policy (issue 17 point 3): ``POST /vehicles`` reaches loopback unless allowed, a cap
on links, ``DELETE /vehicles/{sysid}``, one message for every failed connection, 503 (never
500) when the server is out of file descriptors. Real uvicorn servers on 127.0.0.1."""

from __future__ import annotations

import ipaddress
import os
import resource
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from api.links import ConnectPolicy
from bench.stack import REPO_ROOT, free_port, serve_args, stop_process, wait_until
from gcs.link.transport import TcpLink
from tests.api.conftest import LiveServer
from tests.conftest import MavPeer, free_udp_port

pytestmark = pytest.mark.integration


def test_the_policy_allows_loopback_and_what_the_operator_lists() -> None:
    default = ConnectPolicy.of([], max_links=16)
    assert default.allows("localhost", "127.0.0.1") and default.allows("::1", "::1")
    assert not default.allows("10.1.2.3", "10.1.2.3")
    assert not default.allows("0.0.0.0", "0.0.0.0")  # a listener on every interface
    more = ConnectPolicy.of(["10.0.0.0/8", "Drone-Box", "192.168.1.7"], max_links=16)
    assert more.allows("10.9.9.9", "10.9.9.9") and more.allows("drone-box", "172.16.0.4")
    assert more.allows("192.168.1.7", "192.168.1.7")
    assert not more.allows("192.168.1.8", "192.168.1.8")
    assert ipaddress.ip_network("10.0.0.0/8") in more.networks
    with pytest.raises(ValueError, match="control character"):
        ConnectPolicy.of(["bad\x00host"], max_links=16)


def test_a_failed_connection_says_the_same_whatever_the_cause(
    live_server: Callable[..., LiveServer],
) -> None:
    """A closed loopback port: 409 naming the address, not the errno (refused and filtered
    ports must read alike)."""
    srv = live_server()
    closed = free_port(socket.SOCK_STREAM)
    with srv.client() as c:
        r = c.post("/vehicles", json={"address": f"tcp:127.0.0.1:{closed}"})
    assert r.status_code == 409, r.text
    msg = r.json()["detail"]
    assert f"tcp:127.0.0.1:{closed}" in msg
    assert "refused, unreachable or timed out" in msg and "Errno" not in msg


def test_links_are_capped_and_removed_with_their_vehicle(
    live_server: Callable[..., LiveServer], mav_peer: Callable[..., MavPeer]
) -> None:
    """Two links allowed: the third is 409. A vehicle heard on one of them is removed by
    ``DELETE /vehicles/{sysid}``: gone from ``GET /vehicles``, its link closed (no more
    heartbeats to it), its address free to connect again; a sysid in no link is 404."""
    srv = live_server(max_links=2)
    vehicle = mav_peer(sysid=9, compid=1)
    vehicle.sock.settimeout(0.2)
    other = free_udp_port()
    with srv.client() as c:
        for port in (vehicle.port, other):
            r = c.post("/vehicles", json={"address": f"udpout:127.0.0.1:{port}"})
            assert r.status_code == 201, r.text
        r = c.post("/vehicles", json={"address": f"udpout:127.0.0.1:{free_udp_port()}"})
        assert r.status_code == 409 and "2 links" in r.json()["detail"], r.text

        # the vehicle answers the GCS heartbeat it gets on its link
        _, gcs_addr = vehicle.sock.recvfrom(65536)
        beat = mavlink2.MAVLink_heartbeat_message(2, 12, 1, 6 << 16, 4, 3)
        vehicle.send(beat, gcs_addr)
        wait_until(lambda: 9 in _sysids(c), 10, "sysid 9 on /vehicles", 0.05)

        r = c.delete("/vehicles/9")
        assert r.status_code == 200, r.text
        assert r.json() == {"sysid": 9, "closed_links": [f"udpout:127.0.0.1:{vehicle.port}"]}
        assert 9 not in _sysids(c)
        time.sleep(0.3)  # what was in flight
        _drain(vehicle.sock)
        time.sleep(2.5)  # two heartbeat periods
        assert not _drain(vehicle.sock), "the closed link still sends"
        r = c.post("/vehicles", json={"address": f"udpout:127.0.0.1:{vehicle.port}"})
        assert r.status_code == 201, r.text
        assert c.delete("/vehicles/9").status_code == 404


def _sysids(c: httpx.Client) -> set[int]:
    return {v["sysid"] for v in c.get("/vehicles").json()}


def _drain(sock: socket.socket) -> int:
    n = 0
    while True:
        try:
            sock.recvfrom(65536)
        except TimeoutError:
            return n
        n += 1


@pytest.mark.slow
def test_out_of_file_descriptors_is_503_and_logs_little(tmp_path: Path) -> None:
    """``delaygcs serve`` with a small descriptor limit, filled up by idle TCP connections:
    a request on a connection opened before answers 503 (POST /vehicles, which needs a
    socket) or 200 (GET /missions), never 500, and the server logs a bounded number of
    lines while it is full."""
    limit = 256
    http_port = free_port(socket.SOCK_STREAM)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *serve_args(free_udp_port(), http_port, tmp_path)],
        cwd=REPO_ROOT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_NOFILE, (limit, limit)),
    )
    idle: list[socket.socket] = []
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:  # a pipe nobody reads would block the server's logging
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "serve: ready" in line:
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(30.0), "".join(lines)
        with httpx.Client(base_url=f"http://127.0.0.1:{http_port}", timeout=10.0) as c:
            assert c.get("/missions").status_code == 200  # the connection stays open

            def used() -> int:
                return len(os.listdir(f"/proc/{proc.pid}/fd"))

            for _ in range(limit - used() + 8):
                idle.append(socket.create_connection(("127.0.0.1", http_port)))
            wait_until(lambda: used() >= limit - 1, 10, "the server's descriptors full")
            r = c.post("/vehicles", json={"address": f"udpout:127.0.0.1:{free_udp_port()}"})
            assert r.status_code == 503, r.text
            assert "file descriptors" in r.json()["detail"]
            assert c.get("/missions").status_code in (200, 503)
            time.sleep(2.0)
    finally:
        for s in idle:
            s.close()
        stop_process(proc)
        reader.join(5.0)
    assert len(lines) < 100, f"{len(lines)} lines logged:\n" + "".join(lines[:20])


def test_a_link_whose_autopilot_restarted_is_replaced_not_refused(
    live_server: Callable[..., LiveServer], monkeypatch: pytest.MonkeyPatch
) -> None:
    """An autopilot's TCP port (the outside world: a loopback server that sends one
    HEARTBEAT per connection) stops and comes back on the same port. Posting the address
    again opens a new link (201), not 409 "already connected" to the dead one; posting it
    while the link is connected is still 409. The link's own reconnection is slowed down
    (its backoff is a clock knob) so that the post, not the reconnection, gets there first.
    """
    monkeypatch.setattr(TcpLink, "RECONNECT_BACKOFF_S", (30.0, 30.0))
    port = free_port(socket.SOCK_STREAM)
    srv = live_server()
    with srv.client() as c:
        with _Autopilot(port):
            r = c.post("/vehicles", json={"address": f"tcp:127.0.0.1:{port}"})
            assert r.status_code == 201, r.text
            wait_until(lambda: 7 in _sysids(c), 10, "sysid 7 on /vehicles", 0.05)
            r = c.post("/vehicles", json={"address": f"tcp:127.0.0.1:{port}"})
            assert r.status_code == 409 and "already connected" in r.json()["detail"], r.text
        time.sleep(0.5)  # the link sees its connection closed
        with _Autopilot(port) as restarted:
            r = c.post("/vehicles", json={"address": f"tcp:127.0.0.1:{port}"})
            assert r.status_code == 201, r.text
            wait_until(lambda: restarted.accepted >= 1, 5, "the new connection", 0.05)


class _Autopilot:
    """A TCP server on 127.0.0.1:``port`` that sends each connection a HEARTBEAT of sysid 7
    and closes every connection when it stops."""

    def __init__(self, port: int) -> None:
        self.server = socket.create_server(("127.0.0.1", port), reuse_port=True)
        self.server.settimeout(0.1)
        self.accepted = 0
        self.conns: list[socket.socket] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self) -> _Autopilot:
        self.thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop.set()
        self.thread.join(5)
        for conn in self.conns:
            conn.close()
        self.server.close()

    def _serve(self) -> None:
        mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        beat = mavlink2.MAVLink_heartbeat_message(2, 3, 0x81, 4, 4, 3).pack(mav)
        while not self.stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            self.accepted += 1
            self.conns.append(conn)
            conn.sendall(beat)
