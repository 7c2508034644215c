"""The API safe by default (issue 17 point 4): Host allow-list, JSON for state changes,
no-token binds, no server paths, ``PUT /link`` sets only what it names and numbers only, a cap
on flying missions. Real uvicorn servers (and ``delaygcs serve`` processes) on 127.0.0.1."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from api.guards import host_name
from api.settings import Settings
from api.store import MissionStore
from bench.bench_api import stored_mission
from bench.stack import REPO_ROOT, free_port, serve_args
from tests.api.conftest import LiveServer
from tests.conftest import free_udp_port

pytestmark = pytest.mark.integration


@pytest.mark.parametrize(
    ("header", "name"),
    [
        ("127.0.0.1:8000", "127.0.0.1"),
        ("LocalHost", "localhost"),
        ("[::1]:8000", "::1"),
        ("evil.example:80", "evil.example"),
        ("", ""),
    ],
)
def test_host_name(header: str, name: str) -> None:
    assert host_name(header) == name


def test_a_foreign_host_header_is_400_on_every_route(
    live_server: Callable[..., LiveServer],
) -> None:
    """A DNS-rebinding page sends its own name: refused before any route runs."""
    srv = live_server()
    with srv.client() as c:
        for method, path in (("GET", "/vehicles"), ("POST", "/vehicles"), ("GET", "/")):
            r = c.request(method, path, json={}, headers={"Host": "rebind.example:8000"})
            assert r.status_code == 400, (method, path, r.text)
            assert "--allowed-host" in r.json()["detail"]
        assert c.get("/vehicles", headers={"Host": "localhost:1"}).status_code == 200
    extra = live_server(allowed_hosts=["gcs"])
    with extra.client() as c:
        assert c.get("/vehicles", headers={"Host": "gcs:8000"}).status_code == 200


@pytest.mark.parametrize("ctype", [None, "text/plain", "application/x-www-form-urlencoded"])
def test_state_changes_need_json(live_server: Callable[..., LiveServer], ctype: str | None) -> None:
    """What a cross-site page may send without a preflight is 415, bodyless POSTs too."""
    srv = live_server()
    headers = {} if ctype is None else {"Content-Type": ctype}
    with srv.client() as c:
        for method, path in (
            ("POST", "/missions/m1/stop"),
            ("PUT", "/link"),
            ("POST", "/vehicles"),
        ):
            r = c.request(method, path, content=b"{}", headers=headers)
            assert r.status_code == 415, (method, path, r.text)
        assert c.post("/missions/m1/stop", json={}).status_code == 404  # JSON: the route runs


def test_a_non_loopback_bind_without_a_token_is_refused() -> None:
    refused = Settings(host="0.0.0.0").open_bind_refused()
    assert refused is not None and "--insecure-no-token" in refused
    assert Settings(host="0.0.0.0", api_token="t").open_bind_refused() is None
    assert Settings(host="0.0.0.0", insecure_no_token=True).open_bind_refused() is None
    assert Settings(host="127.0.0.1").open_bind_refused() is None
    assert Settings(host="::1").open_bind_refused() is None


def test_serve_on_every_interface_without_a_token_exits_2(tmp_path: Path) -> None:
    args = serve_args(free_udp_port(), free_port(socket.SOCK_STREAM), tmp_path)
    args[args.index("--host") + 1] = "0.0.0.0"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
    assert proc.returncode == 2, lines
    assert len(lines) == 1 and lines[0].startswith("serve: error: HTTP on 0.0.0.0"), lines


def test_put_link_sets_only_what_it_names_and_numbers_only(
    live_server: Callable[..., LiveServer],
) -> None:
    srv = live_server()
    with srv.client() as c:
        assert c.put("/link", json={"downlink_ms": 200.0}).status_code == 200
        r = c.put("/link", json={"uplink_ms": 100})
        assert r.status_code == 200, r.text
        assert r.json()["configured"]["downlink_ms"] == 200.0  # kept
        for bad in (True, "100"):
            r = c.put("/link", json={"uplink_ms": bad})
            assert r.status_code == 422, (bad, r.text)
        assert c.get("/link").json()["configured"]["uplink_ms"] == 100.0


def test_missions_show_no_server_path(
    tmp_path: Path, live_server: Callable[..., LiveServer]
) -> None:
    """``log_dir`` relative to the data dir (the live server's is ``tmp_path``), also for a
    mission stored by a server with another data dir."""
    store = MissionStore(tmp_path / "missions.sqlite3")
    store.add(stored_mission(1, "completed", log_dir=str(tmp_path / "missions" / "m1")))
    store.add(stored_mission(2, "completed", log_dir="/elsewhere/missions/m2"))
    store.close()
    srv = live_server()
    with srv.client() as c:
        dirs = [m["log_dir"] for m in c.get("/missions").json()]
    assert dirs == ["missions/m1", "missions/m2"]


def test_a_client_without_the_token_cannot_tell_a_route_exists(
    live_server: Callable[..., LiveServer],
) -> None:
    srv = live_server(api_token="t")
    with httpx.Client(base_url=srv.url) as anon:
        assert anon.get("/missions/m1/tlog").status_code == 401
        assert anon.get("/missions/nope").status_code == 401
