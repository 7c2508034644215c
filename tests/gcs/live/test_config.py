"""Live defaults that keep the drone able to stop: the horizon covers the stopping time."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gcs import thesis
from gcs.core.mission import MissionConfig
from gcs.experiments.loop import LoopConfig
from gcs.live.config import LIVE_MODEL, RunnerConfig, live_mission
from tests.conftest import REPO_ROOT


def test_the_live_default_horizon_holds_a_whole_braking_plan() -> None:
    mission = RunnerConfig().mission
    mpc = mission.mpc_config()
    stop_s = mpc.max_speed_m_s / mpc.max_acc_m_s2
    assert mission.horizon_steps * mission.dt_s >= stop_s - 1e-9
    assert mission.horizon_steps == mission.stopping_steps
    # and at another control period the rule, not a number, decides
    coarse = live_mission(dt_s=0.2)
    assert coarse.horizon_steps * 0.2 >= stop_s - 1e-9 > (coarse.horizon_steps - 1) * 0.2


def test_a_shorter_live_horizon_is_refused_unless_asked_for() -> None:
    thesis_horizon = MissionConfig(model=LIVE_MODEL)  # the thesis' 9 steps
    assert thesis_horizon.horizon_steps < thesis_horizon.stopping_steps
    with pytest.raises(ValueError, match="stopping time"):
        RunnerConfig(mission=thesis_horizon)
    assert RunnerConfig(mission=thesis_horizon, allow_short_horizon=True).mission.horizon_steps == 9


def test_the_thesis_scenarios_keep_the_thesis_horizon() -> None:
    assert LoopConfig().mission.horizon_steps == thesis.HORIZON_STEPS == 9


def test_run_refuses_a_short_horizon_with_a_message_and_exit_2() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "run", "avoidance", "--horizon-steps", "9"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "stopping time" in proc.stdout + proc.stderr


@pytest.mark.parametrize("lead", [-1, 16, 2.5, True])
def test_a_velocity_lead_is_whole_steps_within_the_horizon(lead: object) -> None:
    with pytest.raises(ValueError, match="velocity_lead_steps"):
        RunnerConfig(velocity_lead_steps=lead)  # type: ignore[arg-type]
    assert RunnerConfig(velocity_lead_steps=15).velocity_lead_steps == 15  # the horizon
