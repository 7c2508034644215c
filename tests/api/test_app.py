"""The app on a real uvicorn server: health, auth (401/403), errors (404/409/422), restart."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from api.store import ABORT_REASON, MissionStore
from bench.bench_api import stored_mission
from tests.api.conftest import LiveServer

TOKEN = "s3cret-token"
MISSION = {"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}

# (method, path, body, status with the right token: auth passed, then the route decided)
MUTATING: list[tuple[str, str, Any, int]] = [
    ("PUT", "/link", {"uplink_ms": 100.0}, 200),
    ("POST", "/vehicles", {"sysid": 3, "role": "intruder"}, 201),
    ("POST", "/missions", MISSION, 409),  # nothing heard on the link
    ("POST", "/missions/m999/stop", {}, 404),
    ("DELETE", "/vehicles/3", None, 404),
]


@pytest.mark.parametrize(("method", "path", "body", "ok_status"), MUTATING)
def test_token_guards_mutating_routes(
    live_server: Callable[..., LiveServer], method: str, path: str, body: Any, ok_status: int
) -> None:
    srv = live_server(api_token=TOKEN)
    with srv.client() as anon, srv.client("wrong") as wrong, srv.client(TOKEN) as good:
        r = anon.request(method, path, json=body)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        assert wrong.request(method, path, json=body).status_code == 403
        assert good.request(method, path, json=body).status_code == ok_status


def test_with_a_token_reads_need_it_too_unless_public(
    live_server: Callable[..., LiveServer],
) -> None:
    reads = ("/health", "/vehicles", "/link", "/missions", "/missions/m1/tlog")
    srv = live_server(api_token=TOKEN)
    with srv.client() as anon, srv.client("wrong") as wrong, srv.client(TOKEN) as good:
        for path in reads:
            assert anon.get(path).status_code == 401, path
            assert wrong.get(path).status_code == 403, path
            assert good.get(path).status_code in (200, 404), path  # m1 does not exist
        assert anon.get("/").status_code == 200  # the viewer's page asks for the token
    public = live_server(api_token=TOKEN, public_reads=True)
    with public.client() as anon:
        assert anon.get("/vehicles").status_code == 200
        assert anon.put("/link", json={"jitter_ms": 5}).status_code == 401


def test_no_token_configured_means_open(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server()
    with srv.client() as c:
        h = c.get("/health").json()
        assert h["status"] == "ok" and h["auth"] is False and h["vehicles"] == 0
        assert h["listen"][0].startswith("udpin:127.0.0.1:") and not h["listen"][0].endswith(":0")
        assert c.put("/link", json={"jitter_ms": 5}).status_code == 200


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"kind": "avoidance", "controlled_sysid": 1}, "intruder_sysids"),
        ({**MISSION, "kind": "orbit"}, "kind"),
        ({**MISSION, "intruder_sysids": [1]}, "own intruder"),
        ({**MISSION, "intruder_sysids": list(range(2, 13))}, "intruder_sysids"),  # > 10
        ({**MISSION, "horizon_steps": 0}, "horizon_steps"),
        ({**MISSION, "horizon_steps": 9}, "stopping time"),  # unless allow_short_horizon
        ({**MISSION, "dt_s": -0.1}, "dt_s"),
        ({**MISSION, "goal_ned_m": [1.0, 2.0]}, "goal_ned_m"),
        ({**MISSION, "estimator": "kalman"}, "estimator"),
        ({**MISSION, "position_noise_m": 0.2}, "position_noise_m"),  # delayed_state: no bound
        ({**MISSION, "estimator": "delayed_output", "position_noise_m": 0}, "position_noise_m"),
        ({**MISSION, "estimator": "delayed_output", "position_noise_m": 11}, "position_noise_m"),
        ({**MISSION, "terminal": "rest"}, "terminal"),
        ({**MISSION, "intruder_model": "point_mass"}, "intruder_model"),
        ({**MISSION, "solver": "osqp"}, "solver"),
        ({**MISSION, "uplink_ms": -1}, "uplink_ms"),
        ({**MISSION, "stale_limit_s": 0.5}, "stale_limit_s"),  # below a heartbeat period
        ({**MISSION, "stale_limit_s": "soon"}, "stale_limit_s"),
        ({**MISSION, "velocity_lead_steps": -1}, "velocity_lead_steps"),
        ({**MISSION, "velocity_lead_steps": 16}, "beyond the horizon"),  # horizon 15
        ({**MISSION, "surprise": 1}, "surprise"),
    ],
)
def test_mission_validation_is_422_with_the_field(
    live_server: Callable[..., LiveServer], body: dict[str, Any], field: str
) -> None:
    srv = live_server()
    with srv.client() as c:
        r = c.post("/missions", json=body)
    assert r.status_code == 422
    assert field in r.text


@pytest.mark.parametrize(
    ("method", "path", "body", "status"),
    [
        ("PUT", "/link", {"loss_up_pct": 150}, 422),
        ("PUT", "/link", {"per_sysid": {"0": {"uplink_ms": 1}}}, 422),
        ("PUT", "/link", {"per_sysid": {"x": {}}}, 422),
        ("POST", "/vehicles", {}, 422),
        ("POST", "/vehicles", {"address": "carrier-pigeon:1.2.3.4"}, 422),
        ("POST", "/vehicles", {"address": "tcp:10.1.2.3:5760"}, 403),  # not loopback
        ("POST", "/vehicles", {"address": "udpin:0.0.0.0:0"}, 403),  # a listener on every NIC
        ("POST", "/vehicles", {"address": "tcp:a\u0000b:5760"}, 422),  # NUL in the host
        ("POST", "/vehicles", {"address": "tcp:" + "a" * 64 + ".example:5760"}, 422),
        ("DELETE", "/vehicles/77", None, 404),
        ("POST", "/vehicles", {"address": "udpin:127.0.0.1:0"}, 201),
        ("GET", "/missions/nope", None, 404),
        ("GET", "/missions/nope/predictions", None, 404),
        ("GET", "/missions/nope/events", None, 404),
        ("GET", "/missions/nope/log", None, 404),
        ("GET", "/missions/nope/tlog", None, 404),
        ("POST", "/missions/nope/stop", {}, 404),
    ],
)
def test_errors(
    live_server: Callable[..., LiveServer], method: str, path: str, body: Any, status: int
) -> None:
    srv = live_server()
    with srv.client() as c:
        r = c.request(method, path, json=body)
    assert r.status_code == status, r.text
    assert "detail" in r.json() or status == 201


def test_link_per_sysid_and_planner_bounds(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server()
    with srv.client() as c:
        body = {"uplink_ms": 100, "downlink_ms": 200, "per_sysid": {"7": {"jitter_ms": 30}}}
        r = c.put("/link", json=body).json()
    assert r["configured"]["uplink_ms"] == 100 and r["configured"]["downlink_ms"] == 200
    assert r["per_sysid"]["7"]["jitter_ms"] == 30 and r["per_sysid"]["7"]["uplink_ms"] == 100
    assert r["planner"]["7"] == {"uplink_ms": 130.0, "downlink_ms": 230.0}
    assert r["applied"] == [
        {"sysid": 7, "simulated": False, "params": {}, "error": "not heard on the link"}
    ]


def test_restart_marks_running_mission_aborted(
    tmp_path: Path, live_server: Callable[..., LiveServer]
) -> None:
    """A store left by a process that died mid-mission, opened by a new app."""
    store = MissionStore(tmp_path / "missions.sqlite3")
    for seq, status in ((1, "completed"), (2, "running"), (3, "stopped")):
        store.add(
            stored_mission(
                seq,
                status,
                created_unix=1.0e9 + seq,
                started_unix=1.0e9 + seq,
                downlink_ms=100.0,
                request=MISSION,
                metrics={"step": 3},
                log_dir=str(tmp_path / f"m{seq}"),
            )
        )
    store.close()
    srv = live_server()
    with srv.client() as c:
        missions = c.get("/missions").json()
        assert [(m["id"], m["status"]) for m in missions] == [
            ("m1", "completed"),
            ("m2", "aborted"),
            ("m3", "stopped"),
        ]
        assert missions[1]["reason"] == ABORT_REASON
        assert missions[1]["request"]["goal_ned_m"] == [-82.0, -72.0, -10.0]  # thesis default
        r = c.post("/missions/m2/stop", json={})
        assert r.status_code == 409 and "aborted" in r.json()["detail"]
        assert c.get("/").status_code == 200


def test_mission_create_takes_up_to_ten_distinct_intruders() -> None:
    """Issue 9: intruder_sysids is a list of 1..10 distinct sysids; ADS-B slots count too."""
    import pydantic

    from api.schemas import MissionCreate

    ok = MissionCreate(kind="avoidance", controlled_sysid=1, intruder_sysids=list(range(2, 12)))
    assert len(ok.intruder_sysids) == 10
    for bad in (
        {"intruder_sysids": list(range(2, 13))},
        {"intruder_sysids": [2, 2]},
        {"intruder_sysids": [2, 3], "adsb_intruders": 9},
    ):
        with pytest.raises(pydantic.ValidationError):
            MissionCreate(kind="avoidance", controlled_sysid=1, **bad)
