"""API fixtures: a real uvicorn server in a thread on a free 127.0.0.1 TCP port."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn

from api.main import create_app
from api.settings import Settings
from tests.conftest import SimProcess, _start_delaygcs, free_udp_port


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    """A running app: its base URL, settings and the uvicorn server."""

    url: str
    settings: Settings
    server: uvicorn.Server
    thread: threading.Thread

    def client(self, token: str | None = None) -> httpx.Client:
        headers = {} if token is None else {"Authorization": f"Bearer {token}"}
        return httpx.Client(base_url=self.url, headers=headers, timeout=30.0)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(15)


def start_server(tmp: Path, **settings: Any) -> LiveServer:
    """Start ``create_app`` on uvicorn (link on a free UDP port of 127.0.0.1)."""
    port = free_tcp_port()
    cfg = Settings(
        **{
            "listen": "udpin:127.0.0.1:0",
            "host": "127.0.0.1",
            "port": port,
            "data_dir": tmp,
            **settings,
        }
    )
    server = uvicorn.Server(
        uvicorn.Config(create_app(cfg), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 15
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    return LiveServer(f"http://127.0.0.1:{port}", cfg, server, thread)


@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[Callable[..., LiveServer]]:
    """Factory: ``live_server(api_token="t")`` -> a started :class:`LiveServer`, stopped after."""
    servers: list[LiveServer] = []

    def make(**settings: Any) -> LiveServer:
        s = start_server(tmp_path, **settings)
        servers.append(s)
        return s

    yield make
    for s in servers:
        s.stop()


@dataclass
class Stack:
    udp_port: int
    http_port: int
    data_dir: Path
    sim: SimProcess
    serve: SimProcess
    procs: list[SimProcess] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.http_port}"

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30.0)

    def start_serve(self) -> None:
        self.serve = _start_delaygcs(
            [
                "serve",
                "--listen",
                f"udpin:127.0.0.1:{self.udp_port}",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.http_port),
                "--data-dir",
                str(self.data_dir),
            ],
            "serve: ready",
            30.0,
        )
        self.procs.append(self.serve)


def wait_until(cond: Any, timeout_s: float, what: str, period_s: float = 0.2) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(period_s)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.contextmanager
def running_stack(data_dir: Path) -> Iterator[Stack]:
    """Two simulated vehicles (controlled 1, intruder 2) and ``delaygcs serve`` on free ports."""
    udp, http = free_udp_port(), free_tcp_port()
    sim = _start_delaygcs(
        [
            "sim",
            "--bind",
            "127.0.0.1",
            "--vehicles",
            "controlled,intruder",
            "--gcs",
            f"127.0.0.1:{udp}",
            "--port",
            "0",
        ],
        "sim: ready",
        30.0,
    )
    st = Stack(udp, http, data_dir, sim, sim, [sim])
    try:
        st.start_serve()
        with st.client() as c:

            def both_heard() -> bool:
                v = {x["sysid"]: x for x in c.get("/vehicles").json()}
                return all(s in v and v[s]["pos_ned_m"] is not None for s in (1, 2))

            wait_until(both_heard, 15, "both vehicles on /vehicles")
        yield st
    finally:
        for p in reversed(st.procs):
            p.stop()
