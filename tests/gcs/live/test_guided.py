"""The autopilot's guided-mode limits and setpoint content (gcs.live.guided)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.core.mpc.config import MPCConfig
from gcs.live.guided import (
    JERK_OVERSHOOT,
    ParamSetting,
    arducopter_limits,
    guided_limits,
    sent_velocity,
    setpoint_content,
    velocity_lead_steps,
)

ARDUPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
PX4 = mavlink2.MAV_AUTOPILOT_PX4


@pytest.mark.parametrize(("v_max", "a_max"), [(3.0, 2.0), (1.5, 0.7), (10.0, 5.0)])
def test_arducopter_limits_bound_the_plan_and_let_it_be_flown(v_max: float, a_max: float) -> None:
    """Horizontal speed: the norm of the per-axis box within one cm/s; every acceleration
    the plan can ask for is within the vehicle's (rounded up)."""
    mpc = MPCConfig(model="double_integrator3", max_speed_m_s=v_max, max_acc_m_s2=a_max)
    p = {s.name: s.value for s in arducopter_limits(mpc)}
    assert abs(p["WPNAV_SPEED"] - 100 * math.sqrt(2) * v_max) <= 0.5
    assert p["WPNAV_ACCEL"] >= 100 * math.sqrt(2) * a_max
    assert p["WPNAV_ACCEL_Z"] >= 100 * a_max
    assert p["WPNAV_SPEED_UP"] == p["WPNAV_SPEED_DN"] == round(100 * v_max)
    assert all(float(v).is_integer() for k, v in p.items() if k.startswith("WPNAV"))
    # ending the full acceleration at the jerk limit overshoots by a^2 / (2 J)
    for jerk, acc, speed in (
        (p["PSC_JERK_XY"], math.sqrt(2) * a_max, math.sqrt(2) * v_max),
        (p["PSC_JERK_Z"], a_max, v_max),
    ):
        assert acc**2 / (2 * jerk) <= JERK_OVERSHOOT * speed + 1e-12


def test_limits_only_for_ardupilot() -> None:
    mpc = MPCConfig(model="double_integrator3")
    assert guided_limits(ARDUPILOT, mpc) == arducopter_limits(mpc)
    assert guided_limits(PX4, mpc) == ()


@pytest.mark.parametrize(
    ("autopilot", "choice", "content"),
    [
        (ARDUPILOT, "auto", "vel"),
        (PX4, "auto", "pos_vel_acc"),
        (ARDUPILOT, "pos_vel_acc", "pos_vel_acc"),
        (PX4, "vel_acc", "vel_acc"),
    ],
)
def test_setpoint_content(autopilot: int, choice: str, content: str) -> None:
    assert setpoint_content(autopilot, choice) == content  # type: ignore[arg-type]


@pytest.mark.parametrize(("name", "value"), [("", 1.0), ("X" * 17, 1.0), ("WPNAV_SPEED", math.nan)])
def test_param_setting_validates(name: str, value: float) -> None:
    with pytest.raises(ValueError):
        ParamSetting(name=name, value=value, unit="", why="")


@pytest.mark.parametrize(
    ("v_max", "a_max", "dt_s"),
    [(3.0, 2.0, 0.1), (1.5, 0.7, 0.1), (10.0, 5.0, 0.05), (3.0, 2.0, 0.2)],
)
def test_velocity_lead_covers_the_jerk_ramp_of_the_limits_set(
    v_max: float, a_max: float, dt_s: float
) -> None:
    """The lead is the fewest whole steps within which ArduCopter, at the jerk the mission
    sets, ramps up to the plan's full horizontal acceleration."""
    mpc = MPCConfig(model="double_integrator3", max_speed_m_s=v_max, max_acc_m_s2=a_max, dt_s=dt_s)
    jerk = {s.name: s.value for s in arducopter_limits(mpc)}["PSC_JERK_XY"]
    ramp_s = math.sqrt(2) * a_max / jerk
    lead = velocity_lead_steps(ARDUPILOT, "vel", mpc)
    assert lead * dt_s >= ramp_s - 1e-9
    assert (lead - 1) * dt_s < ramp_s


@pytest.mark.parametrize(
    ("autopilot", "content"), [(PX4, "vel"), (ARDUPILOT, "vel_acc"), (ARDUPILOT, "pos_vel_acc")]
)
def test_no_velocity_lead_where_the_setpoint_is_followed_as_sent(
    autopilot: int, content: str
) -> None:
    mpc = MPCConfig(model="double_integrator3")
    assert velocity_lead_steps(autopilot, content, mpc) == 0  # type: ignore[arg-type]


def test_sent_velocity_is_the_plans_led_one_within_the_box() -> None:
    """``vel``: the plan's velocity ``lead`` steps on (at most its last), held to the box;
    the other contents: x_0's (``vel_acc`` held to the box too, ``pos_vel_acc`` as planned)."""
    plan = np.zeros((4, 6))
    plan[:, 3] = [3.5, 2.0, 1.0, 0.5]  # x_0 over the 3 m/s box: a prediction may be
    assert sent_velocity(plan, "vel", 2, 3.0)[0] == 1.0
    assert sent_velocity(plan, "vel", 9, 3.0)[0] == 0.5
    assert sent_velocity(plan, "vel", 0, 3.0)[0] == 3.0
    assert sent_velocity(plan, "vel_acc", 2, 3.0)[0] == 3.0
    assert sent_velocity(plan, "pos_vel_acc", 2, 3.0)[0] == 3.5
