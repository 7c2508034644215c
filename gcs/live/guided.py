r"""How the controlled vehicle is asked to fly the plan: the autopilot's own guided-mode
limits for the mission and the content of the setpoints (sans-I/O).

An autopilot does not fly a SET_POSITION_TARGET_LOCAL_NED as it is: its own position
controller tracks it within its own limits. The MPC's plan is bounded per axis,
:math:`|v_i| \le v_{max}`, :math:`|a_i| \le a_{max}`
(:meth:`gcs.core.mpc.config.MPCConfig.bounds`), so horizontally
:math:`\lVert v_{ne} \rVert \le \sqrt2\,v_{max}` and
:math:`\lVert a_{ne} \rVert \le \sqrt2\,a_{max}`.

ArduCopter
----------
GUIDED shapes the target it is given with a jerk-limited kinematic path bounded by the
waypoint navigator's speed and acceleration (its ``WPNAV_*`` parameters, cm/s and cm/s²)
and the position controller's jerk (``PSC_JERK_*``, m/s³), read when a guided sub-mode
starts its controller, and tracks that with its position and velocity loops. Out of the
box (``WPNAV_SPEED`` 10 m/s, ``WPNAV_ACCEL`` 2.5 m/s², ``WPNAV_ACCEL_Z`` 1 m/s²,
``WPNAV_SPEED_DN`` 1.5 m/s, ``PSC_JERK_XY`` 5 m/s³, read from ArduCopter 4.7 SITL) it can
neither follow the plan's accelerations nor is it kept to the plan's speed.
:func:`arducopter_limits` gives the values that make its limits the plan's; the runner
reads the vehicle's values first, sets these before it takes off and puts the vehicle's
own back when the mission ends (:mod:`gcs.live.runner`).

Setpoint content
----------------
With a position in the setpoint ArduCopter adds its own position correction to the
velocity it is sent, bounded only by ``WPNAV_SPEED`` (the correction, not the sum): a plan
point ahead of the vehicle (the uplink bound is rounded up to a whole step) then adds to
the plan's velocity, and every measurement error becomes a speed-up (moving the position
back to the expected arrival time did not help: 5.04 m/s below). Without a position the
MPC closes the position loop itself, from the measured state through the commands in
flight at every step (the double integrator, :data:`gcs.live.config.LIVE_MODEL`), and the
velocity sent is held to the plan's box. With the plan's acceleration as feed-forward
(``vel_acc``) ArduCopter follows the plan's bang-bang accelerations and its velocity loop
overshoots where one ends (up to 4.77 m/s in seven runs); with the velocity alone
(``vel``) its own jerk-limited shaping approaches each velocity without overshoot, a few
tenths of a second later than the plan. That is what :func:`setpoint_content` picks for
ArduPilot; PX4 and the simulator keep position + velocity + acceleration
(``pos_vel_acc``), which they track without such a correction.

Measured on ArduCopter 4.7 SITL, the avoidance mission flown directly over TCP (largest
true horizontal speed against the plan's 4.24 m/s cap; the acceptance of
``tests/autopilot/test_arducopter.py`` is 4.67 m/s, 10 % over):

==========================================  ========
setpoints, limits                           max m/s
==========================================  ========
``pos_vel_acc``, the vehicle's own           5.25
``pos_vel_acc``, these limits                5.02
``pos_vel_acc`` at the arrival time, these   5.04
``vel_acc``, limits without the jerk         4.87
``vel_acc``, these limits                    4.61
``vel``, these limits                        4.31
==========================================  ========

``vel`` with these limits: 4.33 through ``delaygcs proxy`` at 150/300 ms, 4.37 through the
HTTP API (``vel_acc``: 4.52, and 4.62 and 4.77; a jerk twice as high, 37.8 m/s³, gave
4.62 directly).

Velocity lead
-------------
Sent the plan's velocity at the effect step (:math:`x_0`), ArduCopter reaches it a jerk
ramp late, and every replan starts again from the late measured state: the plan's full
braking (2 m/s² per axis, from 27.6 s on) came out at about 1 m/s², and the vehicle
passed the goal and stopped 3.6 m beyond it, back in the goal tolerance 5 s later (the
mission above, flown directly). :func:`velocity_lead_steps` sends instead the plan's
velocity the ramp later (2 steps); measured on the same mission (direct / through the
proxy at 150/300 ms / through the HTTP API): farthest from the goal after first
entering its tolerance 0.94 / 0.86 / 0.96 m, goal reached after 27.7-27.8 s instead of
33.3, largest true horizontal speed 4.40 / 4.38 / 4.41 m/s (cap 4.24, acceptance 4.67);
0.83-1.02 m and 4.38-4.41 m/s in twelve such flights (four runs of the three; in one
of them a busy loop took a core).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.core.models import VEL
from gcs.core.mpc.config import MPCConfig

SetpointContent = Literal["pos_vel_acc", "vel_acc", "vel"]
"""What a SET_POSITION_TARGET_LOCAL_NED of the plan carries (the rest is masked out)."""
SetpointChoice = Literal["auto", "pos_vel_acc", "vel_acc", "vel"]
"""A user's choice; ``auto``: :func:`setpoint_content` by autopilot."""


@dataclass(frozen=True, kw_only=True, slots=True)
class ParamSetting:
    """One autopilot parameter the mission sets (in the autopilot's own unit)."""

    name: str
    value: float
    unit: str
    why: str

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"ParamSetting: a MAVLink parameter name, got {self.name!r}")
        if not math.isfinite(self.value):
            raise ValueError(f"ParamSetting {self.name}: value must be finite")


def arducopter_limits(mpc: MPCConfig) -> tuple[ParamSetting, ...]:
    r"""ArduCopter's guided-mode limits equal to the plan's bounds (module docstring).

    Horizontal: the norm bounds of the per-axis boxes,
    :math:`\sqrt2\,v_{max}` and :math:`\sqrt2\,a_{max}`; vertical: :math:`v_{max}` up and
    down, :math:`a_{max}`. In cm/s and cm/s², rounded to whole units (up for the
    acceleration, so the vehicle can follow every planned one; to nearest for the speed).
    """
    v_h = math.sqrt(2.0) * mpc.max_speed_m_s
    a_h = math.sqrt(2.0) * mpc.max_acc_m_s2
    return (
        ParamSetting(
            name="WPNAV_SPEED",
            value=float(round(100.0 * v_h)),
            unit="cm/s",
            why="horizontal speed: the plan's per-axis cap, as a norm",
        ),
        ParamSetting(
            name="WPNAV_ACCEL",
            value=float(math.ceil(100.0 * a_h)),
            unit="cm/s/s",
            why="horizontal acceleration: the plan's per-axis bound, as a norm",
        ),
        ParamSetting(
            name="WPNAV_SPEED_UP",
            value=float(round(100.0 * mpc.max_speed_m_s)),
            unit="cm/s",
            why="climb speed: the plan's vertical cap",
        ),
        ParamSetting(
            name="WPNAV_SPEED_DN",
            value=float(round(100.0 * mpc.max_speed_m_s)),
            unit="cm/s",
            why="descent speed: the plan's vertical cap",
        ),
        ParamSetting(
            name="WPNAV_ACCEL_Z",
            value=float(math.ceil(100.0 * mpc.max_acc_m_s2)),
            unit="cm/s/s",
            why="vertical acceleration: the plan's bound",
        ),
        ParamSetting(
            name="PSC_JERK_XY",
            value=_jerk_m_s3(a_h, v_h),
            unit="m/s/s/s",
            why="horizontal jerk: ending the plan's full acceleration overshoots its speed "
            "by at most JERK_OVERSHOOT",
        ),
        ParamSetting(
            name="PSC_JERK_Z",
            value=_jerk_m_s3(mpc.max_acc_m_s2, mpc.max_speed_m_s),
            unit="m/s/s/s",
            why="vertical jerk: as PSC_JERK_XY",
        ),
    )


JERK_OVERSHOOT = 0.05
"""The fraction of the speed cap by which the vehicle may overshoot a planned speed when the
plan ends a full acceleration at once (:func:`arducopter_limits`)."""


def _jerk_m_s3(acc_m_s2: float, speed_m_s: float) -> float:
    r"""The jerk limit :math:`J` whose overshoot :math:`a^2 / (2J)` (acceleration ``acc_m_s2``
    ramped to zero at :math:`J`: :math:`\Delta v = \int_0^{a/J} (a - J t)\,dt`) is
    :data:`JERK_OVERSHOOT` of ``speed_m_s``; rounded up to 0.1 m/s³."""
    jerk = acc_m_s2**2 / (2.0 * JERK_OVERSHOOT * speed_m_s)
    return math.ceil(10.0 * jerk - 1e-9) / 10.0


def guided_limits(autopilot: int, mpc: MPCConfig) -> tuple[ParamSetting, ...]:
    """The parameters a mission sets on a vehicle of ``autopilot`` (MAV_AUTOPILOT); none
    for autopilots whose guided tracking needs none (PX4 and the simulator follow the
    setpoint's velocity as sent)."""
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return arducopter_limits(mpc)
    return ()


def velocity_lead_steps(autopilot: int, content: SetpointContent, mpc: MPCConfig) -> int:
    r"""How many plan steps past the effect step the velocity of a ``vel`` setpoint is taken.

    ArduCopter shapes a velocity target with a jerk-limited path: it reaches a new
    acceleration :math:`a` only after :math:`a / J` (``PSC_JERK_XY`` of
    :func:`arducopter_limits`). Sent the plan's velocity at the effect step
    (:math:`x_0`), it gets there that much late; every replan starts from the late
    measured state again, so a planned full braking :math:`a_{max}` came out as about
    :math:`a_{max} / 2` (module docstring, "Velocity lead") and the vehicle overshot the
    goal. The velocity the plan has :math:`a / J` later is what it should be told:

    .. math:: L = \left\lceil \frac{\sqrt2\,a_{max}}{J\,\Delta t} \right\rceil

    (2 steps at 2 m/s² a step of 0.1 s, :math:`J` = 18.9 m/s³). Zero for the other
    contents (their acceleration feed-forward needs none) and other autopilots (PX4 and
    the simulator follow the velocity as sent).
    """
    if content != "vel" or autopilot != mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return 0
    jerk = next(p.value for p in arducopter_limits(mpc) if p.name == "PSC_JERK_XY")
    return math.ceil(math.sqrt(2.0) * mpc.max_acc_m_s2 / jerk / mpc.dt_s - 1e-9)


def sent_velocity(
    plan_states: np.ndarray, content: SetpointContent, lead_steps: int, cap_m_s: float
) -> np.ndarray:
    """The velocity a setpoint of ``content`` carries for a plan (states ``(N + 1, nx)``,
    :data:`gcs.core.models.VEL`), m/s: the plan's at the effect step (:math:`x_0`), or with ``vel``
    the plan's ``lead_steps`` later (:func:`velocity_lead_steps`, at most :math:`x_N`).
    Without a position it is the whole command: held to the plan's box (``cap_m_s`` per
    axis), as :math:`x_0`, a prediction from the measured state, may be over it."""
    lead = lead_steps if content == "vel" else 0
    vel = np.asarray(plan_states[min(lead, plan_states.shape[0] - 1), VEL], dtype=float)
    if content == "pos_vel_acc":
        return vel.copy()
    return np.clip(vel, -cap_m_s, cap_m_s)


def setpoint_content(autopilot: int, choice: SetpointChoice = "auto") -> SetpointContent:
    """The setpoint content for ``autopilot``: ``choice`` unless ``auto``; then
    ``vel`` for ArduPilot, ``pos_vel_acc`` otherwise (module docstring)."""
    if choice != "auto":
        return choice
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "vel"
    return "pos_vel_acc"
