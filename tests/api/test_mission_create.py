"""``POST /missions``'s body as the core takes it: every mission option the API accepts
reaches the mission the runner flies (issue 18 points 1, 4 and 5); the defaults are the live
defaults."""

from __future__ import annotations

from api.schemas import MissionCreate
from gcs.live.config import live_mission

BODY = {"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}


def test_every_mission_option_reaches_the_mission() -> None:
    req = MissionCreate(
        **BODY,
        estimator="delayed_output",
        position_noise_m=0.2,
        terminal="stop",
        intruder_model="quadrotor12",
        solver="daqp",
    )
    m = req.mission_config()
    assert (m.estimator, m.position_noise_m) == ("delayed_output", 0.2)
    assert (m.terminal, m.intruder_model) == ("stop", "quadrotor12")
    assert m.mpc_config().terminal == "stop"
    assert m.solver == "daqp" and m.mpc_config().solver == "daqp"


def test_the_defaults_are_the_live_mission() -> None:
    req = MissionCreate(**BODY)
    assert req.position_noise_m is None
    assert req.solver == "clarabel"  # Clarabel stays the default (issue 19)
    assert req.mission_config() == live_mission(kind="avoidance")
    noisy = MissionCreate(**BODY, estimator="delayed_output")
    assert noisy.position_noise_m == 0.05  # echoed as what is flown
    assert noisy.mission_config().position_noise_m == 0.05
