"""Algorithm 2 live, end to end (issue 18 points 1 and 3): the simulators measure positions
through 0.2 m of noise (``SIM_POS_NOISE``), the mission asks the API for the
delayed-output estimator with the matching bound (``position_noise_m`` 0.2). The mission
says so in ``GET /missions/{id}``, flies to its end without a filter reset, and its step log
joined with the simulators' truth shows what the method guarantees: every predicted set
held the intruder, no collision, separation at least the safety radius. Real ``delaygcs
sim`` and ``delaygcs serve`` processes on 127.0.0.1, 100 ms injected each way.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.stack import post_mission
from tests.api.conftest import running_stack
from tests.helpers.runs import assert_safe, evaluate
from tests.helpers.sse import mission_events

pytestmark = [pytest.mark.integration, pytest.mark.slow]

NOISE_M = 0.2
DELAY_MS = 100.0


def test_delayed_output_mission_with_the_matching_noise_bound_is_safe(tmp_path: Path) -> None:
    truth = tmp_path / "truth.jsonl"
    sim = (
        *("--uplink-ms", f"{DELAY_MS:g}", "--downlink-ms", f"{DELAY_MS:g}"),
        *("--param", f"SIM_POS_NOISE={NOISE_M:g}"),
        # the tracking scenario's path, started once the follower is up
        *("--param", "SIM_INTR_PATH=1", "--param", "SIM_INTR_DELAY_S=12"),
        *("--truth", str(truth)),
    )
    with running_stack(tmp_path / "serve", *sim) as st, st.client() as c:
        r = post_mission(
            c,
            "tracking",
            estimator="delayed_output",
            position_noise_m=NOISE_M,
            duration_s=12,
            timeout_s=60,
            uplink_ms=DELAY_MS,
            downlink_ms=DELAY_MS,
        )
        assert r.status_code == 201, r.text
        mid = r.json()["id"]
        mission_events(c, mid, 90)
        mission = c.get(f"/missions/{mid}").json()
    req = mission["request"]
    assert (req["estimator"], req["position_noise_m"]) == ("delayed_output", NOISE_M)
    assert mission["status"] == "completed", mission
    m = mission["metrics"]
    assert m["violation"] == "none"
    # noise within the bound never leaves a measurement outside its predicted set
    assert m["estimator_resets"] == {}, m["estimator_resets"]
    metrics = evaluate(st.data_dir / mission["log_dir"] / "steps.jsonl", [truth], DELAY_MS)
    assert_safe(metrics)
