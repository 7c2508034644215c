"""One ``delaygcs serve`` per data dir, and a port it cannot bind is one line (issue 17, 5).

Real processes on 127.0.0.1: the two-vehicle stack (:func:`tests.api.conftest.running_stack`)
with a mission flying, then a second ``serve`` on the same data dir.
"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from bench.stack import free_port, popen_delaygcs, post_mission, serve_args
from tests.api.conftest import running_stack, wait_until
from tests.conftest import free_udp_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _second_serve(data_dir: Path, http_port: int | None = None) -> tuple[int, list[str]]:
    port = http_port if http_port is not None else free_port(socket.SOCK_STREAM)
    proc = popen_delaygcs(serve_args(free_udp_port(), port, data_dir))
    out, _ = proc.communicate(timeout=30)
    return proc.returncode, out.splitlines()


def test_a_second_serve_on_the_same_data_dir_leaves_the_first_flying(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """... and, the first serve flying its one allowed mission (``max_missions`` 1, issue 17
    point 4), a further mission is 429."""
    monkeypatch.setenv("DELAYGCS_MAX_MISSIONS", "1")
    data_dir = tmp_path / "serve"
    with running_stack(data_dir, "--param", "SIM_INTR_DELAY_S=3600") as st, st.client() as c:
        r = post_mission(c, "tracking", duration_s=60)
        assert r.status_code == 201, r.text
        mid = r.json()["id"]
        wait_until(lambda: c.get(f"/missions/{mid}").json()["status"] == "running", 40, "running")
        code, lines = _second_serve(data_dir)
        assert code == 2, lines
        assert lines and lines[-1].startswith("serve: error: data dir"), lines
        assert "in use by another delaygcs serve" in lines[-1]
        assert c.get(f"/missions/{mid}").json()["status"] == "running"
        more = {"kind": "avoidance", "controlled_sysid": 2, "intruder_sysids": [1]}
        r = c.post("/missions", json=more)
        assert r.status_code == 429 and "at most 1 mission" in r.json()["detail"], r.text
        c.post(f"/missions/{mid}/stop", json={})


def test_a_port_in_use_is_one_error_line_and_exit_2(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        code, lines = _second_serve(tmp_path / "serve", taken.getsockname()[1])
    assert code == 2, lines
    assert [ln for ln in lines if ln.strip()] == [lines[-1]], lines
    assert lines[-1].startswith("serve: error: HTTP 127.0.0.1:"), lines
