"""Bodies JSON cannot say honestly: NaN, Infinity, numbers beyond float range (issue 17,
point 4). Python's JSON reader takes them as floats; every one is a 422 with a message
naming the field, never a 500 (a real uvicorn server)."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from tests.api.conftest import LiveServer

pytestmark = pytest.mark.integration

MISSION = '{"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2], "%s": %s}'


@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity", "1e400", "-1e400"])
@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("POST", "/missions", MISSION.replace("%s", "safety_radius_m", 1)),
        ("POST", "/missions", MISSION.replace("%s", "uplink_ms", 1)),
        ("PUT", "/link", '{"%s": %s}'.replace("%s", "downlink_ms", 1)),
    ],
)
def test_non_finite_numbers_are_422_with_the_field(
    live_server: Callable[..., LiveServer], method: str, path: str, body: str, value: str
) -> None:
    srv = live_server()
    with srv.client() as c:
        r = c.request(
            method, path, content=body % value, headers={"content-type": "application/json"}
        )
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail and all("msg" in d for d in detail)
    field = body.split('"')[-2]  # the key right before the value
    assert any(field in [str(x) for x in d["loc"]] for d in detail), detail
