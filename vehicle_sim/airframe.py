"""The simulated quadrotor's airframe and its onboard autopilot's limits and gains, in one place.

The rigid-body numbers are :class:`gcs.core.models.QuadrotorParams` -- the same
mass and inertia the GCS's linear model :func:`gcs.core.models.quadrotor12` uses,
so that model is the hover linearisation of this plant. Everything else is
the autopilot's: limits in the style of PX4's ``MPC_TILTMAX_AIR``,
``MC_*RATE_MAX``, ``MPC_XY_VEL_MAX``, ``MPC_Z_VEL_MAX_*``, and the gains of
the cascade position -> velocity -> attitude -> rate (our choices, tuned on
this plant: see ``tests/vehicle_sim/test_autopilot.py`` for the step response
they give).

Motor layout (quad X, PX4 numbering from 0; FRD body axes, l = arm / sqrt 2)::

    index  position        x (fwd)  y (right)  spin (from above)
    0      front-right     +l       +l         CCW
    1      rear-left       -l       -l         CCW
    2      front-left      +l       -l         CW
    3      rear-right      -l       +l         CW
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcs.core.models import QuadrotorParams

#: Sign of each motor's thrust in the roll torque tau_x = l * sum(s_i T_i) (FRD).
ROLL_SIGNS: tuple[float, float, float, float] = (-1.0, 1.0, 1.0, -1.0)
#: Sign of each motor's thrust in the pitch torque tau_y = l * sum(s_i T_i).
PITCH_SIGNS: tuple[float, float, float, float] = (1.0, -1.0, 1.0, -1.0)
#: Sign of each motor's thrust in the yaw torque tau_z = k * sum(s_i T_i) (CCW rotors +).
YAW_SIGNS: tuple[float, float, float, float] = (1.0, 1.0, -1.0, -1.0)


@dataclass(frozen=True, kw_only=True)
class Airframe:
    """Plant parameters plus the autopilot's limits and gains (units on every line)."""

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    """Mass, inertia, arm, drag, motor limits and lag (shared with gcs.core.models)."""
    physics_rate_hz: float = 400.0
    """Fixed integration and control rate, Hz."""
    tilt_limit_rad: float = math.radians(35.0)
    """Maximum commanded tilt of the thrust axis from vertical, rad (PX4 MPC_TILTMAX_AIR)."""
    max_rate_rad_s: float = math.radians(220.0)
    """Maximum commanded body rate per axis, rad/s (PX4 MC_ROLLRATE_MAX)."""
    max_speed_h_m_s: float = 5.0
    """Maximum horizontal speed setpoint, m/s (PX4 MPC_XY_VEL_MAX)."""
    max_speed_v_m_s: float = 2.0
    """Maximum vertical speed setpoint, m/s (PX4 MPC_Z_VEL_MAX_UP/DN)."""
    land_speed_m_s: float = 0.7
    """Descent speed in LAND, m/s (PX4 MPC_LAND_SPEED)."""
    takeoff_accept_m: float = 0.2
    """Altitude error at which TAKEOFF is complete, m."""
    min_thrust_fraction: float = 0.08
    """Lowest collective thrust in flight, as a fraction of 4 * max_thrust_per_motor_n."""
    max_thrust_fraction: float = 0.9
    """Highest collective thrust, fraction of 4 * max_thrust_per_motor_n (room for torque)."""
    idle_thrust_fraction: float = 0.05
    """Per-motor thrust when armed on the ground, fraction of max_thrust_per_motor_n."""
    landed_time_s: float = 0.3
    """Ground contact this long in LAND means landed (then disarm), s."""
    hover_endurance_s: float = 1200.0
    """Battery life at hover thrust, s; drain is proportional to total thrust."""

    pos_p_1_s: float = 1.6
    """Position error -> velocity setpoint gain, 1/s (PX4 MPC_XY_P)."""
    pos_p_z_1_s: float = 1.2
    """Vertical position error -> velocity setpoint gain, 1/s (PX4 MPC_Z_P)."""
    vel_p_1_s: float = 4.0
    """Velocity error -> acceleration gain, 1/s (PX4 MPC_XY_VEL_P_ACC)."""
    vel_i_1_s2: float = 0.3
    """Velocity error integral -> acceleration gain, 1/s^2 (PX4 MPC_XY_VEL_I_ACC)."""
    vel_i_limit_m_s2: float = 2.0
    """Bound on the integral term's acceleration, per axis, m/s^2."""
    att_p_1_s: float = 7.0
    """Roll/pitch attitude error -> rate setpoint gain, 1/s (PX4 MC_ROLL_P)."""
    yaw_p_1_s: float = 3.0
    """Yaw error -> yaw rate setpoint gain, 1/s (PX4 MC_YAW_P)."""
    rate_p_1_s: float = 22.0
    """Roll/pitch rate error -> angular acceleration gain, 1/s."""
    yaw_rate_p_1_s: float = 8.0
    """Yaw rate error -> angular acceleration gain, 1/s."""
    max_yaw_rate_rad_s: float = math.radians(120.0)
    """Maximum commanded yaw rate, rad/s (PX4 MC_YAWRATE_MAX)."""

    def __post_init__(self) -> None:
        if not isinstance(self.params, QuadrotorParams):
            raise TypeError("Airframe.params must be a gcs.core.models.QuadrotorParams")
        positive = (
            "physics_rate_hz",
            "max_rate_rad_s",
            "max_speed_h_m_s",
            "max_speed_v_m_s",
            "land_speed_m_s",
            "takeoff_accept_m",
            "landed_time_s",
            "hover_endurance_s",
            "pos_p_1_s",
            "pos_p_z_1_s",
            "vel_p_1_s",
            "att_p_1_s",
            "yaw_p_1_s",
            "rate_p_1_s",
            "yaw_rate_p_1_s",
            "max_yaw_rate_rad_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Airframe.{name} must be finite and > 0, got {value!r}")
        for name in ("vel_i_1_s2", "vel_i_limit_m_s2", "idle_thrust_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Airframe.{name} must be finite and >= 0, got {value!r}")
        if not (0.0 < self.tilt_limit_rad < math.pi / 2):
            raise ValueError(
                f"Airframe.tilt_limit_rad must be in (0, pi/2), got {self.tilt_limit_rad}"
            )
        if not (0.0 <= self.min_thrust_fraction < self.max_thrust_fraction <= 1.0):
            raise ValueError("Airframe: need 0 <= min_thrust_fraction < max_thrust_fraction <= 1")
        p = self.params
        if self.max_thrust_fraction * 4 * p.max_thrust_per_motor_n <= p.hover_thrust_n:
            raise ValueError("Airframe.max_thrust_fraction leaves no thrust above hover")

    @property
    def dt_s(self) -> float:
        """Physics tick, s (1 / physics_rate_hz)."""
        return 1.0 / self.physics_rate_hz

    @property
    def arm_xy_m(self) -> float:
        """Motor offset along each body axis in the X layout, l = arm_length / sqrt(2), m."""
        return self.params.arm_length_m / math.sqrt(2.0)

    @property
    def max_total_thrust_n(self) -> float:
        """All four motors at full thrust, N."""
        return 4.0 * self.params.max_thrust_per_motor_n
