"""Algorithm 2 live with more noise than it assumes (issue 18 point 2): the simulator adds
0.2 m of position noise, the GCS's delayed-output filter assumes 0.05 m. Measurements then
fall outside the predicted sets; each such step starts the filter again from the measurement
(counted, logged) instead of raising, so the mission flies to its end with a setpoint every
step. The real runner in-process, the real simulator on 127.0.0.1.
"""

from __future__ import annotations

import asyncio

import pytest

from gcs.live.config import live_mission
from gcs.live.runner import MissionRunner
from gcs.steplog import read_jsonl
from tests.helpers.runs import LiveFlight, runner_config


@pytest.mark.integration
@pytest.mark.slow
def test_noise_above_the_bound_resets_the_filter_and_the_mission_flies_on(
    flight: LiveFlight,
) -> None:
    mission = live_mission(kind="tracking", estimator="delayed_output", position_noise_m=0.05)
    config = runner_config(
        flight.gcs_port, mission=mission, duration_s=8.0, timeout_s=60.0, log_dir=flight.log_dir
    )
    flight.sim(extra=("--param", "SIM_POS_NOISE=0.2"))
    summary = asyncio.run(MissionRunner(config).run())
    assert summary.status == "completed", summary
    assert summary.estimator_resets.get(2, 0) >= 1, summary
    lines = list(read_jsonl(flight.steps))
    steps = [ln["step"] for ln in lines]
    assert steps == list(range(steps[0], steps[0] + len(steps)))  # not one step skipped
    assert all(ln["command"]["pos_ned_m"] is not None for ln in lines)  # a setpoint each
    resets = [r for ln in lines for r in ln["estimator_resets"]]
    assert len(resets) == summary.estimator_resets[2]
    assert all(r["sysid"] == 2 and r["gap_m"] > 0 for r in resets)
