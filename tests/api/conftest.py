"""API fixtures: a real uvicorn server in a thread on a free 127.0.0.1 TCP port, and the
two-vehicle stack of ``delaygcs sim`` and ``delaygcs serve`` subprocesses.

The servers and command lines are the API benchmarks' (:mod:`bench.stack`).
"""

from __future__ import annotations

import contextlib
import functools
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from bench.stack import (
    LiveServer,
    free_port,
    serve_args,
    start_server,
    two_vehicle_sim_args,
    vehicles_heard,
    wait_until,
)
from tests.conftest import SimProcess, _start_delaygcs, closing_factory, free_udp_port

__all__ = ["LiveServer", "Stack", "running_stack", "start_server", "wait_until"]


@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[Callable[..., LiveServer]]:
    """Factory: ``live_server(api_token="t")`` -> a started :class:`LiveServer`, stopped after."""
    yield from closing_factory(functools.partial(start_server, tmp_path), LiveServer.stop)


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
            serve_args(self.udp_port, self.http_port, self.data_dir), "serve: ready", 30.0
        )
        self.procs.append(self.serve)


@contextlib.contextmanager
def running_stack(data_dir: Path, *sim_args: str) -> Iterator[Stack]:
    """Two simulated vehicles (controlled 1, intruder 2; ``sim_args`` added to their
    command line) and ``delaygcs serve`` on free ports, once both vehicles are heard."""
    udp, http = free_udp_port(), free_port(socket.SOCK_STREAM)
    sim = _start_delaygcs(two_vehicle_sim_args(udp, *sim_args), "sim: ready", 30.0)
    st = Stack(udp, http, data_dir, sim, sim, [sim])
    try:
        st.start_serve()
        with st.client() as c:
            wait_until(lambda: vehicles_heard(c), 15, "both vehicles on /vehicles")
        yield st
    finally:
        for p in reversed(st.procs):
            p.stop()
