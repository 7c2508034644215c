"""The MPC on DAQP, live and end to end (issue 19): ``POST /missions`` with ``solver``
``daqp`` flies the thesis avoidance mission through real ``delaygcs sim`` and ``delaygcs
serve`` processes on 127.0.0.1 (100 ms injected each way). The mission says which solver it
asked for, every step of its step log was answered by DAQP or handed to Clarabel with
DAQP's reason (counted in the metrics), it reaches its goal, and joined with the simulator's
truth it shows what the method guarantees."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.stack import post_mission
from tests.api.conftest import running_stack
from tests.helpers.runs import assert_safe, evaluate
from tests.helpers.sse import mission_events

pytestmark = [pytest.mark.integration, pytest.mark.slow]

DELAY_MS = 100.0


def test_an_avoidance_mission_on_daqp_is_safe_and_says_what_solved_each_step(
    tmp_path: Path,
) -> None:
    truth = tmp_path / "truth.jsonl"
    sim = (
        *("--uplink-ms", f"{DELAY_MS:g}", "--downlink-ms", f"{DELAY_MS:g}"),
        "--truth",
        str(truth),
    )
    with running_stack(tmp_path / "serve", *sim) as st, st.client() as c:
        r = post_mission(
            c, "avoidance", solver="daqp", timeout_s=90, uplink_ms=DELAY_MS, downlink_ms=DELAY_MS
        )
        assert r.status_code == 201, r.text
        mid = r.json()["id"]
        mission_events(c, mid, 120)
        mission = c.get(f"/missions/{mid}").json()
    assert mission["request"]["solver"] == "daqp"
    assert mission["status"] == "completed", mission
    m = mission["metrics"]
    assert m["goal_reached"] is True and m["violation"] == "none"
    steps_log = st.data_dir / mission["log_dir"] / "steps.jsonl"
    lines = [json.loads(ln) for ln in steps_log.read_text().splitlines()]
    solver = [ln["solver"] for ln in lines if "solver" in ln]
    assert len(solver) > 100
    by_daqp = [s for s in solver if s["reason"] == "daqp: optimal"]
    handed = [s for s in solver if s["solver_fallback"] is not None]
    # every step is DAQP's answer or one it handed to Clarabel, saying why
    assert len(by_daqp) + len(handed) == len(solver)
    assert all(s["reason"].startswith(f"daqp: {s['solver_fallback']}; clarabel: ") for s in handed)
    assert m["solver_fallbacks"] == len(handed)
    assert len(by_daqp) >= 0.9 * len(solver)
    assert_safe(evaluate(steps_log, [truth], DELAY_MS))
