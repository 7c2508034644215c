"""Go to the start (issue 20 point 6): after take-off the runner leads the vehicle to the
mission's start and holds it there before the mission's loop begins, so the encounter
happens where it is planned even when the vehicle took off elsewhere (an autopilot takes
off where it stands). The real runner in-process, the real simulator on 127.0.0.1.
"""

from __future__ import annotations

import asyncio

import numpy as np

from gcs import thesis
from gcs.live.config import GOTO_TOLERANCE_M, live_mission
from gcs.live.runner import MissionRunner
from gcs.steplog import read_jsonl
from tests.helpers.runs import LiveFlight, runner_config


def test_the_vehicle_flies_to_the_start_before_the_mission(flight: LiveFlight) -> None:
    sim_start = np.array(thesis.CONTROLLED_START_NED_M)  # where the simulator spawns it
    start = sim_start + np.array([3.0, -4.0, 0.0])  # 5 m away
    lines: list[str] = []
    config = runner_config(
        flight.gcs_port,
        mission=live_mission(kind="tracking"),
        duration_s=1.0,
        timeout_s=60.0,
        goto_start=True,
        start_ned_m=tuple(start),
        log_dir=flight.log_dir,
    )
    flight.sim()
    summary = asyncio.run(MissionRunner(config, progress=lines.append).run())
    assert summary.status == "completed", summary
    assert any("flying 5.0 m to the mission's start" in ln for ln in lines), lines
    assert any(ln.startswith("at the start after") for ln in lines), lines
    first = next(iter(read_jsonl(flight.steps)))
    own = np.array(first["own"]["pos_ned_m"])
    assert np.linalg.norm(own[:2] - start[:2]) <= GOTO_TOLERANCE_M + 0.3  # measured, moving on


def test_goto_start_is_on_for_the_thesis_geometry_only() -> None:
    assert runner_config(1).goes_to_start  # avoidance to the thesis goal
    assert not runner_config(1, mission=live_mission(kind="tracking")).goes_to_start
    other_goal = live_mission(goal_ned_m=(5.0, 5.0, -10.0))
    assert not runner_config(1, mission=other_goal).goes_to_start
    assert runner_config(1, mission=other_goal, goto_start=True).goes_to_start
    assert not runner_config(1, goto_start=False).goes_to_start
