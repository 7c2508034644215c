"""Live demo: two simulated vehicles, the GCS service, Table 3.1 avoidance over HTTP.

Starts ``delaygcs sim --vehicles controlled,intruder`` (a subprocess), serves
the API and viewer in this process, injects the thesis' delays with
``PUT /link``, starts the avoidance mission with ``POST /missions``, prints
the viewer URL, one progress line per second and the summary. ``--once``
exits after the mission; otherwise it keeps serving until Ctrl-C. Every
request goes over HTTP to the real server, as a user's would.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gcs.cli.common import Option, add_options, on_stop_signals

_OPTIONS: tuple[Option, ...] = (
    ("--host", str, "127.0.0.1", "HTTP bind address"),
    ("--http-port", int, 8000, "HTTP port (0: any free)"),
    ("--mavlink-port", int, 14550, "UDP port the GCS listens on (127.0.0.1)"),
    ("--data-dir", Path, Path("out/demo/live"), "mission logs and the SQLite store"),
    ("--uplink-ms", float, 100.0, "injected uplink delay"),
    ("--downlink-ms", float, 200.0, "injected downlink delay"),
)
"""Where the demo serves and listens, and the delays it injects: (flag, type, default, help)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the live demo."""
    parser.add_argument("--once", action="store_true", help="exit when the mission ended")
    add_options(parser, _OPTIONS)


def run(args: argparse.Namespace) -> int:
    """Run the demo; 0 when the mission completed."""
    import asyncio

    try:
        return asyncio.run(_main(args))
    except (KeyboardInterrupt, asyncio.CancelledError):
        return 130


async def _main(args: argparse.Namespace) -> int:
    import asyncio
    import contextlib
    import socket
    import sys

    import uvicorn

    from api.main import create_app
    from api.settings import Settings
    from gcs import console

    # Ctrl-C / SIGTERM cancel this task, so the finally below stops server and simulator.
    me = asyncio.current_task()
    assert me is not None
    on_stop_signals(me.cancel)
    http_port = args.http_port
    if http_port == 0:
        with socket.socket() as s:
            s.bind((args.host, 0))
            http_port = int(s.getsockname()[1])
    settings = Settings(
        listen=f"udpin:127.0.0.1:{args.mavlink_port}",
        host=args.host,
        port=http_port,
        data_dir=args.data_dir,
    )
    server = _server(
        uvicorn.Config(create_app(settings), host=args.host, port=http_port, log_level="warning")
    )
    serve = asyncio.create_task(server.serve())
    sim = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "gcs.cli",
        "sim",
        "--bind",
        "127.0.0.1",
        "--vehicles",
        "controlled,intruder",
        "--gcs",
        f"127.0.0.1:{args.mavlink_port}",
        "--port",
        "0",
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.DEVNULL,
    )
    url = f"http://{args.host}:{http_port}"
    try:
        while not server.started:
            if serve.done():
                console.emit("demo: the HTTP server did not start")
                return 1
            await asyncio.sleep(0.05)
        console.emit(f"demo: viewer at {url}/  (API docs at {url}/docs)")
        code = await _fly(_Http(url), args, console)
        if not args.once:
            console.emit("demo: still serving; Ctrl-C to quit")
            await serve
        return code
    finally:
        if sim.returncode is None:
            sim.terminate()
        server.should_exit = True
        with contextlib.suppress(BaseException):
            await asyncio.wait_for(serve, 15)
        with contextlib.suppress(BaseException):
            await asyncio.wait_for(sim.wait(), 10)


def _server(config: Any) -> Any:
    """A uvicorn server that leaves the signals alone: Ctrl-C and SIGTERM end the whole
    demo (its ``finally`` stops the server and the simulator), not only the server."""
    import contextlib
    from collections.abc import Iterator

    import uvicorn

    class _Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            yield

    return _Server(config)


class _Reply:
    def __init__(self, status_code: int, text: str) -> None:
        self.status_code = status_code
        self.text = text

    def json(self) -> Any:
        import json

        return json.loads(self.text)


class _Http:
    """A minimal HTTP client on the standard library (the demo needs no test extras)."""

    def __init__(self, base_url: str, timeout_s: float = 30.0) -> None:
        self.base_url = base_url
        self.timeout_s = timeout_s

    def _request(self, method: str, path: str, body: Any) -> _Reply:
        import json
        import urllib.error
        import urllib.request

        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(
            self.base_url + path,
            data=data,
            method=method,
            headers={"Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                return _Reply(resp.status, resp.read().decode())
        except urllib.error.HTTPError as err:
            return _Reply(err.code, err.read().decode())

    async def get(self, path: str) -> _Reply:
        import asyncio

        return await asyncio.to_thread(self._request, "GET", path, None)

    async def put(self, path: str, json: Any) -> _Reply:
        import asyncio

        return await asyncio.to_thread(self._request, "PUT", path, json)

    async def post(self, path: str, json: Any) -> _Reply:
        import asyncio

        return await asyncio.to_thread(self._request, "POST", path, json)


async def _fly(c: Any, args: argparse.Namespace, console: Any) -> int:
    import asyncio
    import time

    deadline = time.monotonic() + 20
    while True:
        heard = {v["sysid"] for v in (await c.get("/vehicles")).json() if v["pos_ned_m"]}
        if {1, 2} <= heard:
            break
        if time.monotonic() > deadline:
            console.emit("demo: the simulated vehicles were not heard")
            return 1
        await asyncio.sleep(0.2)
    link = (
        await c.put("/link", json={"uplink_ms": args.uplink_ms, "downlink_ms": args.downlink_ms})
    ).json()
    for a in link["applied"]:
        console.emit(f"demo: sysid {a['sysid']} delays set: {a['params']}")
    r = await c.post(
        "/missions", json={"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}
    )
    if r.status_code != 201:
        console.emit(f"demo: mission refused: {r.status_code} {r.text}")
        return 1
    mission = r.json()
    mid = mission["id"]
    req = mission["request"]
    noise = req["position_noise_m"]
    console.emit(
        f"demo: mission {mid} started (goal {req['goal_ned_m']} NED m; estimator "
        f"{req['estimator']}{'' if noise is None else f', position noise within {noise} m'})"
    )
    while mission["status"] in ("pending", "running"):
        await asyncio.sleep(1.0)
        mission = (await c.get(f"/missions/{mid}")).json()
        m = mission["metrics"]
        sep, med = m["min_separation_m"], m["solve_ms_median"]
        console.emit(
            f"demo: {mission['status']:8s} step {m['step']:4d}  min separation "
            f"{'-' if sep is None else f'{sep:.2f}'} m  solver median "
            f"{'-' if med is None else f'{med:.2f}'} ms"
        )
    m = mission["metrics"]
    console.emit_table(
        [
            {
                "mission": mid,
                "status": mission["status"],
                "reason": mission["reason"],
                "steps": m["step"],
                "min_separation_m": m["min_separation_m"],
                "solve_ms_median": m["solve_ms_median"],
                "solve_ms_p99": m["solve_ms_p99"],
                "infeasible_steps": m["infeasible_steps"],
            }
        ],
        title="demo: mission summary",
    )
    console.emit(f"demo: logs in {mission['log_dir']}")
    return 0 if mission["status"] == "completed" else 1
