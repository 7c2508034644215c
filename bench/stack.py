"""The API stack on 127.0.0.1, as the API benchmarks run it and the tests that run it too.

- ``delaygcs`` subprocesses of this checkout (``python -m gcs.cli``, unbuffered, stdout
  and stderr on one text pipe) and how to stop one;
- the command lines of the two-vehicle stack: ``delaygcs sim`` with the controlled
  vehicle 1 and the intruder 2, ``delaygcs serve`` listening to them;
- the app on uvicorn in a daemon thread of this process;
- free ports, and waiting for a condition.

Everything binds to 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import httpx
    import uvicorn

    from api.settings import Settings

REPO_ROOT = Path(__file__).resolve().parents[1]
LOCALHOST = "127.0.0.1"
STACK_SYSIDS = (1, 2)
"""The controlled vehicle and the intruder of :func:`two_vehicle_sim_args`."""


def free_port(kind: socket.SocketKind) -> int:
    """A port of ``kind`` (``socket.SOCK_DGRAM``: UDP, ``SOCK_STREAM``: TCP) on 127.0.0.1
    that was free a moment ago."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOCALHOST, 0))
        return int(s.getsockname()[1])


def popen_delaygcs(args: Sequence[str]) -> subprocess.Popen[str]:
    """Start ``delaygcs ARGS`` of this checkout; its stdout and stderr on one text pipe."""
    return subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", *args],
        cwd=REPO_ROOT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


@contextlib.contextmanager
def running(
    args: Sequence[str], ready: str, timeout_s: float = 30.0
) -> Iterator[subprocess.Popen[str]]:
    """``delaygcs ARGS`` started, once it printed a line containing ``ready``; stopped on
    exit (:func:`stop_process`). RuntimeError when it did not get ready in ``timeout_s``."""
    p = popen_delaygcs(args)
    try:
        deadline = time.monotonic() + timeout_s
        assert p.stdout is not None
        for line in p.stdout:
            if ready in line:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"{args[0]} did not start")
        else:
            raise RuntimeError(f"{args[0]} exited before it was ready")
        yield p
    finally:
        stop_process(p)


def stop_process(proc: subprocess.Popen[str], timeout_s: float = 10.0) -> int:
    """SIGTERM (unless it has exited) and wait ``timeout_s``, then kill; the exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def two_vehicle_sim_args(gcs_port: int, *extra: str) -> list[str]:
    """``delaygcs sim`` of the controlled vehicle 1 and the intruder 2 on 127.0.0.1 (any
    local ports), sending to the GCS at 127.0.0.1:``gcs_port``; ``extra`` appended."""
    return [
        "sim",
        "--bind",
        LOCALHOST,
        "--vehicles",
        "controlled,intruder",
        "--gcs",
        f"{LOCALHOST}:{gcs_port}",
        "--port",
        "0",
        *extra,
    ]


def serve_args(gcs_port: int, http_port: int, data_dir: Path) -> list[str]:
    """``delaygcs serve`` listening on 127.0.0.1:``gcs_port`` (UDP), answering HTTP on
    127.0.0.1:``http_port``, its store and mission logs in ``data_dir``."""
    return [
        "serve",
        "--listen",
        f"udpin:{LOCALHOST}:{gcs_port}",
        "--host",
        LOCALHOST,
        "--port",
        str(http_port),
        "--data-dir",
        str(data_dir),
    ]


def vehicles_heard(client: httpx.Client, sysids: Sequence[int] = STACK_SYSIDS) -> bool:
    """Whether ``GET /vehicles`` lists every one of ``sysids`` with a position."""
    v = {x["sysid"]: x for x in client.get("/vehicles").json()}
    return all(s in v and v[s]["pos_ned_m"] is not None for s in sysids)


def post_mission(client: httpx.Client, kind: str, **fields: Any) -> httpx.Response:
    """``POST /missions`` of a ``kind`` mission of the stack's vehicles (controlled sysid 1,
    intruder 2); ``fields``: the rest of the body (``duration_s``, ``timeout_s``, ...)."""
    body = {"kind": kind, "controlled_sysid": 1, "intruder_sysids": [2], **fields}
    return client.post("/missions", json=body)


def wait_until(cond: Callable[[], Any], timeout_s: float, what: str, period_s: float = 0.2) -> Any:
    """The first true value of ``cond()``, asked every ``period_s`` for ``timeout_s``.

    Raises
    ------
    RuntimeError
        When ``cond()`` stayed false (``what`` names it in the message).
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if got := cond():
            return got
        time.sleep(period_s)
    raise RuntimeError(f"timed out waiting for {what}")


@dataclass(frozen=True)
class LiveServer:
    """A running app: its base URL, settings, and the uvicorn server with its thread."""

    url: str
    settings: Settings
    server: uvicorn.Server
    thread: threading.Thread

    def client(self, token: str | None = None) -> httpx.Client:
        """An HTTP client of the app (with ``token`` as its bearer token)."""
        import httpx

        headers = {} if token is None else {"Authorization": f"Bearer {token}"}
        return httpx.Client(base_url=self.url, headers=headers, timeout=30.0)

    def stop(self, timeout_s: float = 15.0) -> None:
        """Ask uvicorn to exit and wait for its thread."""
        self.server.should_exit = True
        self.thread.join(timeout_s)


def start_server(data_dir: Path, start_timeout_s: float = 15.0, **settings: Any) -> LiveServer:
    """Start ``create_app`` on uvicorn in a daemon thread, on a free TCP port of 127.0.0.1.

    Parameters
    ----------
    data_dir : Path
        The store and the mission logs.
    start_timeout_s : float
        How long uvicorn may take to start, s.
    **settings
        :class:`api.settings.Settings` fields over the defaults here: the link on any
        free UDP port of 127.0.0.1 (``udpin:127.0.0.1:0``), HTTP on 127.0.0.1.

    Raises
    ------
    RuntimeError
        When uvicorn did not start in time.
    """
    import uvicorn

    from api.main import create_app
    from api.settings import Settings

    port = free_port(socket.SOCK_STREAM)
    cfg = Settings(
        **{
            "listen": f"udpin:{LOCALHOST}:0",
            "host": LOCALHOST,
            "port": port,
            "data_dir": data_dir,
            **settings,
        }
    )
    server = uvicorn.Server(
        uvicorn.Config(create_app(cfg), host=LOCALHOST, port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + start_timeout_s
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    return LiveServer(f"http://{LOCALHOST}:{port}", cfg, server, thread)
