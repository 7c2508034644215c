r"""The simulated vehicle's onboard autopilot: modes, failsafes and a cascaded controller.

Sans-I/O: the autopilot owns its simulated time ``time_s``, advanced only by
:meth:`Autopilot.step` (one physics tick of ``1 / physics_rate_hz``); no
clocks, sockets or threads. The MAVLink endpoint turns messages into the
method calls below and reads the properties for telemetry.

Controller (one pass per tick; PX4's multicopter cascade, Brescianini,
Hehn & D'Andrea 2013, "Nonlinear quadrocopter attitude control", and Lee,
Leok & McClamroch 2010 for the attitude from a thrust vector):

1. position -> velocity: :math:`v_{sp} = K_p (p_{sp} - p) + v_{ff}`, horizontal
   norm limited to ``max_speed_h_m_s``, vertical to ``max_speed_v_m_s``;
2. velocity -> acceleration: :math:`a_{sp} = K_v (v_{sp} - v) + K_i \int (v_{sp} - v) + a_{ff}`,
   the integral frozen on the axes whose output saturated (anti-windup);
3. acceleration -> thrust vector with drag and gravity compensation,
   :math:`F = m (a_{sp} - g e_d) + c v` (inverting the plant's
   :math:`m \dot v = F_{thrust} + m g e_d - c v`), limited to the tilt cone
   ``tilt_limit_rad`` and the collective range (vertical first);
4. thrust vector + yaw -> attitude setpoint :math:`R_d = [b_1, b_2, b_3]`,
   :math:`b_3 = -F/\lVert F\rVert`, :math:`b_2 \propto b_3 \times (\cos\psi, \sin\psi, 0)`,
   :math:`b_1 = b_2 \times b_3`; collective :math:`T = -F \cdot b_3(q)` on the
   current body axis;
5. attitude -> rates: :math:`\omega_{sp} = 2 K_{att}\,\mathrm{vec}(q^* \otimes q_d)`
   (sign-fixed), limited per axis;
6. rates -> torques: :math:`\tau = I K_\omega (\omega_{sp} - \omega) + \omega \times I\omega`;
7. mixing: the inverse of the X allocation of :mod:`vehicle_sim.airframe`,
   :math:`T_i = T/4 + s^x_i\tau_x/(4l) + s^y_i\tau_y/(4l) + s^z_i\tau_z/(4k)`,
   with desaturation (yaw dropped first, then roll/pitch scaled, then the
   collective shifted into the motor range).

Intruder role: in AUTO the acceleration setpoint comes from
:class:`vehicle_sim.intruder.IntruderGuidance` (inside ``margin`` of the
contract); in every mode the acceleration setpoint is clipped to that margin
and a *thrust governor* picks the collective so that the next tick's true
kinematic acceleration -- predicted from the current attitude, the motor lag
and the exact drag integration of :mod:`vehicle_sim.physics` -- satisfies
:math:`(\lVert a_h\rVert/a_h)^2 + (a_v/a_v)^2 \le 0.97^2`. The quadratic
:math:`\sum_i s_i (a_{0,i} + T w_i)^2 \le \rho^2` in the collective ``T`` gives
the admissible interval in closed form.

Failsafes (controlled role): GCS heartbeat lost for ``gcs_heartbeat_timeout_s``
-> HOLD, then after ``failsafe_land_after_s`` more -> LAND; streamed setpoints
stopping for ``setpoint_timeout_s`` in GUIDED -> HOLD at the current position.
Mode changes are evaluated after each tick, so they happen at the first tick
whose time is at or past the deadline.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar, overload

import numpy as np

from gcs.thesis import ALTITUDE_M
from gcs.validation import as_finite_array, require_positive
from vehicle_sim.airframe import Airframe
from vehicle_sim.control_math import govern_collective, quat_from_columns
from vehicle_sim.intruder import IntruderBehaviour, IntruderGuidance
from vehicle_sim.physics import (
    BodyFloats,
    BodyState,
    body_floats,
    body_state,
    ground_state,
    hover_state,
    plant_constants,
    step_floats,
)

logger = logging.getLogger(__name__)


class FlightMode(enum.Enum):
    """Flight modes, named after what they do (the endpoint maps them to PX4/ArduCopter)."""

    STANDBY = "STANDBY"
    """On the ground, idle (armed: motors at idle; disarmed: off)."""
    TAKEOFF = "TAKEOFF"
    """Climb to the takeoff altitude above the current position, then HOLD."""
    HOLD = "HOLD"
    """Hold a position (PX4 Hold / ArduCopter LOITER)."""
    GUIDED = "GUIDED"
    """Follow position targets (PX4 OFFBOARD / ArduCopter GUIDED)."""
    LAND = "LAND"
    """Descend at the land speed, disarm on touchdown."""
    BRAKE = "BRAKE"
    """Stop as quickly as the limits allow, then hold where stopped."""
    AUTO = "AUTO"
    """Intruder: fly its own path."""


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE values."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class CommandResult(enum.IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


def _opt_vec(value: object, name: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = as_finite_array(value, f"PositionTarget.{name}", ndim=1, shape=(3,)).copy()
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, kw_only=True)
class PositionTarget:
    """A setpoint in local NED; None fields are ignored (MAVLink type_mask).

    With a position, velocity and acceleration act as feed-forward; with only
    a velocity, the position loop is off (nothing is integrated in position);
    with only an acceleration, both outer loops are off.
    """

    pos_ned_m: np.ndarray | None = None
    """Position, local NED, m, shape (3,)."""
    vel_ned_m_s: np.ndarray | None = None
    """Velocity, NED, m/s, shape (3,)."""
    acc_ned_m_s2: np.ndarray | None = None
    """Acceleration, NED, m/s^2, shape (3,)."""
    yaw_rad: float | None = None
    """Heading, rad (0 = north, positive clockwise from above)."""
    yaw_rate_rad_s: float | None = None
    """Heading rate, rad/s; used when ``yaw_rad`` is None."""

    def __post_init__(self) -> None:
        for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2"):
            object.__setattr__(self, name, _opt_vec(getattr(self, name), name))
        for name in ("yaw_rad", "yaw_rate_rad_s"):
            value = getattr(self, name)
            if value is not None:
                value = float(value)
                if not math.isfinite(value):
                    raise ValueError(f"PositionTarget.{name} must be finite, got {value!r}")
                object.__setattr__(self, name, value)


@dataclass(frozen=True, kw_only=True)
class AutopilotConfig:
    """Role, timeouts and start condition of one simulated vehicle."""

    role: Literal["controlled", "intruder"] = "controlled"
    """``"controlled"`` follows the GCS; ``"intruder"`` flies its own path, ignores setpoints."""
    setpoint_timeout_s: float = 1.0
    """Streamed setpoints older than this in GUIDED -> HOLD, s (PX4 1.0, ArduPilot 3.0)."""
    gcs_heartbeat_timeout_s: float = 3.0
    """No GCS heartbeat for this long -> failsafe HOLD, s."""
    failsafe_land_after_s: float = 5.0
    """Failsafe HOLD lasts this long before LAND, s."""
    takeoff_alt_m: float = ALTITUDE_M
    """Default takeoff altitude above the current position, m."""
    intruder: IntruderBehaviour | None = None
    """The intruder's path; None with role ``"intruder"`` means ``IntruderBehaviour()``."""
    require_gcs_heartbeat: bool = True
    """Arm the heartbeat failsafe only after a first GCS heartbeat (else from time 0)."""
    start_in_air: bool = False
    """Start hovering at the start position, armed (intruder: in AUTO; controlled: HOLD)."""
    guided_on_ground: bool = False
    """ArduCopter semantics: GUIDED may be selected while disarmed on the ground (the
    usual order is mode GUIDED, arm, takeoff), arming keeps it, and a takeoff in
    GUIDED ends holding in GUIDED rather than switching to HOLD (LOITER)."""

    def __post_init__(self) -> None:
        if self.role not in ("controlled", "intruder"):
            raise ValueError(
                f"AutopilotConfig.role must be 'controlled' or 'intruder', got {self.role!r}"
            )
        require_positive(
            self,
            ("setpoint_timeout_s", "gcs_heartbeat_timeout_s", "takeoff_alt_m"),
        )
        if not (math.isfinite(self.failsafe_land_after_s) and self.failsafe_land_after_s >= 0):
            raise ValueError("AutopilotConfig.failsafe_land_after_s must be finite and >= 0")
        if self.intruder is not None and not isinstance(self.intruder, IntruderBehaviour):
            raise TypeError("AutopilotConfig.intruder must be an IntruderBehaviour or None")


#: Failsafe reasons reported in :attr:`Autopilot.failsafe`.
FAILSAFE_GCS_HEARTBEAT = "gcs_heartbeat_lost"
FAILSAFE_SETPOINT_TIMEOUT = "setpoint_timeout"

_FLYING_MODES = (
    FlightMode.TAKEOFF,
    FlightMode.HOLD,
    FlightMode.GUIDED,
    FlightMode.BRAKE,
    FlightMode.AUTO,
)
_BRAKE_STOPPED_M_S = 0.2

_T = TypeVar("_T")

_Vec3 = tuple[float, float, float]
_Quat = tuple[float, float, float, float]


class _ReadOnly(Generic[_T]):
    """A public read-only attribute that reads a private one (a one-line property).

    ``time_s = _ReadOnly[float]("_time_s")`` in a class body makes ``obj.time_s``
    return ``obj._time_s``; assigning to ``obj.time_s`` raises ``AttributeError``.
    """

    def __init__(self, private_name: str) -> None:
        self._private_name = private_name
        self._public_name = private_name

    def __set_name__(self, owner: type, name: str) -> None:
        self._public_name = name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> _ReadOnly[_T]: ...
    @overload
    def __get__(self, obj: object, owner: type | None = None) -> _T: ...
    def __get__(self, obj: object | None, owner: type | None = None) -> _T | _ReadOnly[_T]:
        if obj is None:
            return self
        value: _T = getattr(obj, self._private_name)
        return value

    def __set__(self, obj: object, value: object) -> None:
        raise AttributeError(f"{type(obj).__name__}.{self._public_name} is read-only")


class Autopilot:
    """One simulated vehicle: plant state, modes, failsafes and controller (mutable, sans-I/O).

    Parameters
    ----------
    config : AutopilotConfig
    airframe : Airframe
    start_pos_ned_m : ndarray, shape (3,)
        Start position, local NED, m. On the ground (``start_in_air`` False)
        only north/east are used (d = 0).
    rng : numpy.random.Generator
        Randomness (the intruder's random path when its behaviour has no seed).
    """

    def __init__(
        self,
        config: AutopilotConfig,
        airframe: Airframe,
        start_pos_ned_m: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        self._cfg = config
        self._af = airframe
        start = as_finite_array(start_pos_ned_m, "start_pos_ned_m", ndim=1, shape=(3,))
        self._dt = airframe.dt_s
        self._plant = plant_constants(airframe, self._dt)
        self._thrust_total_n = 0.0
        self._tick = 0
        self._time_s = 0.0
        self._intruder = config.role == "intruder"
        behaviour = config.intruder if config.intruder is not None else IntruderBehaviour()
        self._behaviour: IntruderBehaviour | None = behaviour if self._intruder else None
        self._guidance: IntruderGuidance | None = (
            IntruderGuidance(behaviour, start, rng) if self._intruder else None
        )
        self._ignored_setpoints = 0

        p = airframe.params
        self._ell = airframe.arm_xy_m
        self._tmax_motor = p.max_thrust_per_motor_n
        self._tmin_total = airframe.min_thrust_fraction * airframe.max_total_thrust_n
        self._tmax_total = airframe.max_thrust_fraction * airframe.max_total_thrust_n
        self._tan_tilt = math.tan(airframe.tilt_limit_rad)

        # setpoint (internal, per loop)
        self._sp_pos = [float(start[0]), float(start[1]), float(start[2])]
        self._pos_h_on = True
        self._pos_v_on = True
        self._sp_vel = [0.0, 0.0, 0.0]
        self._vel_on = True
        self._sp_acc = [0.0, 0.0, 0.0]
        self._sp_yaw = 0.0
        self._sp_yaw_rate: float | None = None
        self._integ = [0.0, 0.0, 0.0]
        self._sat_h = False
        self._sat_v = False
        self._brake_stopped = False
        self._auto_acc = (0.0, 0.0, 0.0)

        self._last_setpoint_time_s: float | None = None
        self._guided_target: PositionTarget | None = None
        self._streaming = False
        self._last_hb_time_s: float | None = None
        self._failsafe: str | None = None
        self._failsafe_since_s: float | None = None
        self._landed_since_s: float | None = None
        self._battery_pct = 100.0
        self._takeoff_alt_d = 0.0
        self._takeoff_from_guided = False

        if config.start_in_air:
            if start[2] >= 0:
                raise ValueError("start_in_air needs start_pos_ned_m with d < 0 (above ground)")
            body = hover_state(start, airframe)
            self._armed = True
            if self._intruder:
                self._mode = FlightMode.AUTO
            else:
                self._mode = FlightMode.HOLD
        else:
            body = ground_state(start[:2])
            self._sp_pos[2] = 0.0
            self._armed = False
            self._mode = FlightMode.STANDBY
        self._thrust_total_n = float(body.motor_thrust_n.sum())
        self._bf = body_floats(body)
        self._body: BodyState | None = body

    # -- read-only state -------------------------------------------------------------------

    time_s = _ReadOnly[float]("_time_s")
    """Simulated time since start, s (advanced only by :meth:`step`)."""
    body_floats = _ReadOnly[BodyFloats]("_bf")
    """Plant state at ``time_s`` on plain floats (read every tick without building arrays)."""

    @property
    def body(self) -> BodyState:
        """Plant state at ``time_s``."""
        if self._body is None:
            self._body = body_state(self._bf)
        return self._body

    mode = _ReadOnly[FlightMode]("_mode")
    """Current flight mode."""
    armed = _ReadOnly[bool]("_armed")
    """Motors armed."""
    config = _ReadOnly[AutopilotConfig]("_cfg")
    """The configuration this autopilot runs."""
    airframe = _ReadOnly[Airframe]("_af")
    """The airframe this autopilot flies."""
    intruder_behaviour = _ReadOnly[IntruderBehaviour | None]("_behaviour")
    """The intruder's path and acceleration contract (None for the controlled role)."""
    last_setpoint_time_s = _ReadOnly[float | None]("_last_setpoint_time_s")
    """Sim time of the last :meth:`set_position_target`, s (None: never)."""
    last_gcs_heartbeat_time_s = _ReadOnly[float | None]("_last_hb_time_s")
    """Sim time of the last GCS heartbeat, s (None: never)."""
    failsafe = _ReadOnly[str | None]("_failsafe")
    """Reason of the active failsafe (``"gcs_heartbeat_lost"``, ``"setpoint_timeout"``)."""
    battery_remaining_pct = _ReadOnly[float]("_battery_pct")
    """Remaining battery, %, draining with total thrust."""
    ignored_setpoints = _ReadOnly[int]("_ignored_setpoints")
    """Setpoints the intruder received and ignored."""

    @property
    def role(self) -> str:
        """``"controlled"`` or ``"intruder"``."""
        return self._cfg.role

    @property
    def landed_state(self) -> LandedState:
        """MAV_LANDED_STATE of the vehicle."""
        if self._bf.on_ground:
            return LandedState.ON_GROUND
        if self._mode is FlightMode.TAKEOFF:
            return LandedState.TAKEOFF
        if self._mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def current_target(self) -> PositionTarget:
        """The setpoint the controller is applying (for POSITION_TARGET_LOCAL_NED)."""
        yaw = self._sp_yaw if self._sp_yaw_rate is None else None
        if self._mode is FlightMode.AUTO:
            return PositionTarget(acc_ned_m_s2=np.array(self._auto_acc), yaw_rad=self._sp_yaw)
        pos: list[float] | None = None
        if self._pos_h_on or self._pos_v_on:
            pos = [
                self._sp_pos[0] if self._pos_h_on else self._bf.pn,
                self._sp_pos[1] if self._pos_h_on else self._bf.pe,
                self._sp_pos[2] if self._pos_v_on else 0.0,
            ]
        vel = self._sp_vel if self._vel_on else None
        acc = self._sp_acc if any(self._sp_acc) or not self._vel_on else None
        return PositionTarget(
            pos_ned_m=None if pos is None else np.array(pos),
            vel_ned_m_s=None if vel is None else np.array(vel),
            acc_ned_m_s2=None if acc is None else np.array(acc),
            yaw_rad=yaw,
            yaw_rate_rad_s=self._sp_yaw_rate,
        )

    @property
    def yaw_rad(self) -> float:
        """Current heading, rad (ZYX yaw of the attitude)."""
        bf = self._bf
        qw, qx, qy, qz = bf.qw, bf.qx, bf.qy, bf.qz
        return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))

    # -- commands --------------------------------------------------------------------------

    def arm(self) -> CommandResult:
        """Arm the motors; only on the ground with battery left."""
        if self._armed:
            return CommandResult.ACCEPTED
        if not self._bf.on_ground or self._battery_pct <= 0.0:
            return CommandResult.DENIED
        self._armed = True
        if not (self._cfg.guided_on_ground and self._mode is FlightMode.GUIDED):
            self._mode = FlightMode.STANDBY
        self._clear_failsafe()
        self._reset_integrators()
        logger.info("armed at t=%.3f s", self._time_s)
        return CommandResult.ACCEPTED

    def disarm(self, force: bool = False) -> CommandResult:
        """Disarm; refused in the air unless ``force`` (then the vehicle falls)."""
        if not self._armed:
            return CommandResult.ACCEPTED
        if not self._bf.on_ground and not force:
            return CommandResult.DENIED
        self._do_disarm()
        return CommandResult.ACCEPTED

    def set_mode(self, mode: FlightMode) -> CommandResult:
        """Switch mode (MAV_CMD_DO_SET_MODE / SET_MODE)."""
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(None)
        if mode is FlightMode.LAND:
            return self.land()
        if mode is FlightMode.HOLD:
            return self.hold()
        if mode is FlightMode.STANDBY:
            if not self._bf.on_ground:
                return CommandResult.DENIED
            self._mode = FlightMode.STANDBY
            return CommandResult.ACCEPTED
        if (
            mode is FlightMode.GUIDED
            and self._cfg.guided_on_ground
            and not self._armed
            and self._bf.on_ground
            and not self._intruder
        ):
            self._mode = FlightMode.GUIDED  # preselected; motors stay off until armed
            self._set_hold(self._pos_list())
            self._streaming = False
            return CommandResult.ACCEPTED
        if not self._armed:
            return CommandResult.DENIED
        if mode is FlightMode.BRAKE:
            if self._bf.on_ground:
                return CommandResult.DENIED
            self._enter_brake()
            return CommandResult.ACCEPTED
        if mode is FlightMode.GUIDED:
            if self._intruder:
                return CommandResult.UNSUPPORTED
            self._clear_failsafe()
            self._mode = FlightMode.GUIDED
            recent = self._guided_target is not None and (
                self._last_setpoint_time_s is not None
                and self._time_s - self._last_setpoint_time_s < self._cfg.setpoint_timeout_s
            )
            if recent and self._guided_target is not None:
                self._apply_target(self._guided_target)
                self._streaming = True
            else:
                self._set_hold(self._pos_list())
                self._streaming = False
            return CommandResult.ACCEPTED
        if mode is FlightMode.AUTO:
            if not self._intruder or self._guidance is None:
                return CommandResult.UNSUPPORTED
            if self._bf.on_ground:
                return CommandResult.DENIED
            self._enter_auto()
            return CommandResult.ACCEPTED
        return CommandResult.UNSUPPORTED

    def takeoff(self, alt_m: float | None) -> CommandResult:
        """Climb to ``alt_m`` (default ``config.takeoff_alt_m``) above home, then HOLD.

        The intruder goes on to AUTO when the altitude is reached.
        """
        if not self._armed:
            return CommandResult.DENIED
        alt = self._cfg.takeoff_alt_m if alt_m is None or math.isnan(alt_m) else float(alt_m)
        if not (math.isfinite(alt) and alt > 0):
            return CommandResult.DENIED
        n, e, _ = self._pos_list()
        self._set_hold([n, e, -alt])
        self._takeoff_alt_d = -alt
        self._takeoff_from_guided = self._mode is FlightMode.GUIDED
        self._mode = FlightMode.TAKEOFF
        self._clear_failsafe()
        return CommandResult.ACCEPTED

    def land(self) -> CommandResult:
        """Descend at the land speed where it is; disarm on touchdown."""
        if not self._armed:
            return CommandResult.DENIED
        if self._bf.on_ground:
            self._do_disarm()
            return CommandResult.ACCEPTED
        self._enter_land()
        return CommandResult.ACCEPTED

    def hold(self) -> CommandResult:
        """Hold the current position."""
        if not self._armed:
            return CommandResult.DENIED
        self._set_hold(self._pos_list())
        self._mode = FlightMode.HOLD
        return CommandResult.ACCEPTED

    def reposition(self, pos_ned_m: np.ndarray) -> CommandResult:
        """Go to ``pos_ned_m`` and hold there, in GUIDED (MAV_CMD_DO_REPOSITION).

        NaN components keep the current value of that axis. Not subject to
        the setpoint timeout (it is one command, not a stream).
        """
        if self._intruder:
            return CommandResult.DENIED
        if not self._armed or self._bf.on_ground:
            return CommandResult.TEMPORARILY_REJECTED
        arr = np.asarray(pos_ned_m, dtype=np.float64)
        if arr.shape != (3,) or np.any(np.isinf(arr)):
            return CommandResult.DENIED
        cur = self._pos_list()
        target = [cur[i] if math.isnan(float(arr[i])) else float(arr[i]) for i in range(3)]
        if target[2] > 0:
            return CommandResult.DENIED
        self._clear_failsafe()
        self._set_hold(target)
        self._mode = FlightMode.GUIDED
        self._streaming = False
        return CommandResult.ACCEPTED

    def set_position_target(self, target: PositionTarget) -> None:
        """Receive a streamed setpoint (SET_POSITION_TARGET_LOCAL_NED).

        Controlled role: recorded (time, for the setpoint timeout) and applied
        in GUIDED. Intruder role: ignored and counted.
        """
        if self._intruder:
            self._ignored_setpoints += 1
            return
        self._last_setpoint_time_s = self._time_s
        self._guided_target = target
        if self._mode is FlightMode.GUIDED:
            self._apply_target(target)
            self._streaming = True

    def gcs_heartbeat(self) -> None:
        """A GCS heartbeat arrived now; clears a heartbeat failsafe (the mode stays)."""
        self._last_hb_time_s = self._time_s
        if self._failsafe == FAILSAFE_GCS_HEARTBEAT:
            self._clear_failsafe()

    # -- the tick --------------------------------------------------------------------------

    def step(self) -> None:
        """Advance one physics tick: controller, plant, mode logic, failsafes, timeouts."""
        c0, c1, c2, c3 = self._control()
        bf = step_floats(self._bf, c0, c1, c2, c3, self._plant)
        self._bf = bf
        self._body = None
        total = bf.t0 + bf.t1 + bf.t2 + bf.t3
        self._thrust_total_n = total
        self._tick += 1
        self._time_s = self._tick * self._dt
        if self._armed:
            drain = 100.0 * total / self._af.params.hover_thrust_n * self._dt
            left = self._battery_pct - drain / self._af.hover_endurance_s
            self._battery_pct = 0.0 if left < 0.0 else left
        self._update_modes()

    # -- mode logic ------------------------------------------------------------------------

    def _pos_list(self) -> list[float]:
        bf = self._bf
        return [bf.pn, bf.pe, bf.pd]

    def _reset_integrators(self) -> None:
        self._integ = [0.0, 0.0, 0.0]

    def _clear_failsafe(self) -> None:
        self._failsafe = None
        self._failsafe_since_s = None

    def _do_disarm(self) -> None:
        self._armed = False
        self._mode = FlightMode.STANDBY
        self._streaming = False
        self._landed_since_s = None
        self._reset_integrators()
        logger.info("disarmed at t=%.3f s", self._time_s)

    def _set_hold(self, pos: list[float]) -> None:
        self._sp_pos = [pos[0], pos[1], pos[2]]
        self._pos_h_on = True
        self._pos_v_on = True
        self._sp_vel = [0.0, 0.0, 0.0]
        self._vel_on = True
        self._sp_acc = [0.0, 0.0, 0.0]
        if self._sp_yaw_rate is not None:
            self._sp_yaw_rate = None
        self._brake_stopped = False

    def _enter_land(self) -> None:
        pos = self._pos_list()
        self._set_hold([pos[0], pos[1], 0.0])
        self._pos_v_on = False
        self._sp_vel = [0.0, 0.0, self._af.land_speed_m_s]
        self._landed_since_s = None
        self._mode = FlightMode.LAND

    def _enter_brake(self) -> None:
        self._set_hold(self._pos_list())
        self._pos_h_on = False
        self._pos_v_on = False
        self._brake_stopped = False
        self._mode = FlightMode.BRAKE

    def _enter_failsafe_hold(self, reason: str) -> None:
        """HOLD where the vehicle is, with failsafe ``reason`` active from now."""
        self._set_hold(self._pos_list())
        self._mode = FlightMode.HOLD
        self._streaming = False
        self._failsafe = reason
        self._failsafe_since_s = self._time_s

    def _enter_auto(self) -> None:
        if self._guidance is not None:
            self._guidance.reset(self._time_s)
        self._mode = FlightMode.AUTO

    def _apply_target(self, target: PositionTarget) -> None:
        zero = [0.0, 0.0, 0.0]
        vel = zero if target.vel_ned_m_s is None else target.vel_ned_m_s.tolist()
        acc = zero if target.acc_ned_m_s2 is None else target.acc_ned_m_s2.tolist()
        if target.pos_ned_m is not None:
            self._sp_pos = target.pos_ned_m.tolist()
            self._pos_h_on = self._pos_v_on = True
            self._vel_on = True
        elif target.vel_ned_m_s is not None:
            self._pos_h_on = self._pos_v_on = False
            self._vel_on = True
        elif target.acc_ned_m_s2 is not None:
            self._pos_h_on = self._pos_v_on = False
            self._vel_on = False
        else:
            self._pos_h_on = self._pos_v_on = False
            self._vel_on = True
        self._sp_vel = list(vel)
        self._sp_acc = list(acc)
        if target.yaw_rad is not None:
            self._sp_yaw = target.yaw_rad
            self._sp_yaw_rate = None
        elif target.yaw_rate_rad_s is not None:
            self._sp_yaw_rate = target.yaw_rate_rad_s

    def _update_modes(self) -> None:
        t = self._time_s
        body = self._bf
        mode = self._mode
        if mode is FlightMode.TAKEOFF:
            if (
                abs(body.pd - self._takeoff_alt_d) < self._af.takeoff_accept_m
                and abs(body.vd) < 0.3
            ):
                if self._intruder:
                    self._enter_auto()
                elif self._cfg.guided_on_ground and self._takeoff_from_guided:
                    self._mode = FlightMode.GUIDED  # ArduCopter: holds at altitude in GUIDED
                    self._streaming = False
                else:
                    self._mode = FlightMode.HOLD
        elif mode is FlightMode.LAND:
            if body.on_ground:
                if self._landed_since_s is None:
                    self._landed_since_s = t
                elif t - self._landed_since_s >= self._af.landed_time_s - 1e-9:
                    self._do_disarm()
            else:
                self._landed_since_s = None
        elif mode is FlightMode.BRAKE and not self._brake_stopped:
            vn, ve, vd = body.vn, body.ve, body.vd
            if vn * vn + ve * ve + vd * vd < _BRAKE_STOPPED_M_S**2:
                self._set_hold(self._pos_list())
                self._brake_stopped = True
        if body.on_ground:
            self._reset_integrators()
        if self._intruder or not self._armed:
            return
        # failsafes of the controlled role
        eps = 1e-9
        hb_ref = self._last_hb_time_s
        if hb_ref is None and not self._cfg.require_gcs_heartbeat:
            hb_ref = 0.0
        airborne = not body.on_ground
        if hb_ref is not None and t - hb_ref >= self._cfg.gcs_heartbeat_timeout_s - eps:
            if self._failsafe != FAILSAFE_GCS_HEARTBEAT:
                if airborne and self._mode in _FLYING_MODES:
                    logger.warning("GCS heartbeat lost at t=%.3f s: HOLD", t)
                    self._enter_failsafe_hold(FAILSAFE_GCS_HEARTBEAT)
            elif (
                self._mode is FlightMode.HOLD
                and self._failsafe_since_s is not None
                and t - self._failsafe_since_s >= self._cfg.failsafe_land_after_s - eps
            ):
                logger.warning("GCS heartbeat still lost at t=%.3f s: LAND", t)
                self._enter_land()
        if (
            self._mode is FlightMode.GUIDED
            and self._streaming
            and self._last_setpoint_time_s is not None
            and t - self._last_setpoint_time_s >= self._cfg.setpoint_timeout_s - eps
        ):
            logger.warning("setpoints stopped at t=%.3f s: HOLD", t)
            self._enter_failsafe_hold(FAILSAFE_SETPOINT_TIMEOUT)

    # -- controller ------------------------------------------------------------------------

    # The clips below are conditional expressions, the same values as min(max(x, lo), hi)
    # for lo <= hi (NaN included): the builtins' call cost was a sixth of a tick.

    def _control(self) -> tuple[float, float, float, float]:
        """Motor commands for this tick, N (the cascade of the module notes)."""
        if not self._armed:
            return (0.0, 0.0, 0.0, 0.0)
        if self._mode is FlightMode.STANDBY:
            idle = self._af.idle_thrust_fraction * self._tmax_motor
            return (idle, idle, idle, idle)
        pn, pe, pd, vn, ve, vd, _, _, _, qw, qx, qy, qz, wx, wy, wz, *_ = self._bf
        pos = (pn, pe, pd)
        vel = (vn, ve, vd)
        quat = (qw, qx, qy, qz)
        rates = (wx, wy, wz)
        an, ae, ad = self._acceleration_setpoint(pos, vel)
        fn, fe, fd = self._thrust_vector(an, ae, ad, vel)
        total, q_des = self._attitude_setpoint(fn, fe, fd, vel, quat, rates)
        tx, ty, tz = self._rate_torques(q_des, quat, rates)
        return self._mix(total, tx, ty, tz)

    def _acceleration_setpoint(self, pos: _Vec3, vel: _Vec3) -> tuple[float, float, float]:
        """Steps 1-2: position -> velocity -> acceleration (or the intruder's guidance),
        clipped to the intruder's contract margin."""
        af = self._af
        dt = self._dt
        pn, pe, pd = pos
        vn, ve, vd = vel
        if self._mode is FlightMode.AUTO and self._guidance is not None:
            an, ae, ad = self._guidance.acceleration_floats(self._time_s, pn, pe, pd, vn, ve, vd)
            self._auto_acc = (an, ae, ad)
        else:
            sv, sa = self._sp_vel, self._sp_acc
            if self._pos_h_on:
                sp = self._sp_pos
                vsn = af.pos_p_1_s * (sp[0] - pn) + sv[0]
                vse = af.pos_p_1_s * (sp[1] - pe) + sv[1]
            else:
                vsn, vse = sv[0], sv[1]
            vsd = af.pos_p_z_1_s * (self._sp_pos[2] - pd) + sv[2] if self._pos_v_on else sv[2]
            sh = math.hypot(vsn, vse)
            if sh > af.max_speed_h_m_s:
                f = af.max_speed_h_m_s / sh
                vsn, vse = vsn * f, vse * f
            vmax = af.max_speed_v_m_s
            vsd = -vmax if vsd < -vmax else (vmax if vsd > vmax else vsd)
            if self._vel_on:
                en, ee, ed = vsn - vn, vse - ve, vsd - vd
                ig = self._integ
                ki = af.vel_i_1_s2
                if ki > 0:
                    lim = af.vel_i_limit_m_s2 / ki
                    if not self._sat_h:
                        i0, i1 = ig[0] + en * dt, ig[1] + ee * dt
                        ig[0] = -lim if i0 < -lim else (lim if i0 > lim else i0)
                        ig[1] = -lim if i1 < -lim else (lim if i1 > lim else i1)
                    if not self._sat_v:
                        i2 = ig[2] + ed * dt
                        ig[2] = -lim if i2 < -lim else (lim if i2 > lim else i2)
                kv = af.vel_p_1_s
                an = kv * en + ki * ig[0] + sa[0]
                ae = kv * ee + ki * ig[1] + sa[1]
                ad = kv * ed + ki * ig[2] + sa[2]
            else:
                an, ae, ad = sa[0], sa[1], sa[2]
        beh = self._behaviour
        if beh is not None:
            r2 = (an * an + ae * ae) / beh.max_acc_h_m_s2**2 + (ad / beh.max_acc_v_m_s2) ** 2
            if r2 > beh.margin**2:
                f = beh.margin / math.sqrt(r2)
                an, ae, ad = an * f, ae * f, ad * f
        return an, ae, ad

    def _thrust_vector(
        self, an: float, ae: float, ad: float, vel: _Vec3
    ) -> tuple[float, float, float]:
        """Step 3: F = m (a - g e_d) + c v, in the tilt cone and the collective range
        (the saturation flags freeze the integrators of step 2)."""
        p = self._af.params
        m, g, c = p.mass_kg, p.gravity_m_s2, p.drag_coeff_kg_s
        vn, ve, vd = vel
        fn = m * an + c * vn
        fe = m * ae + c * ve
        f_up = -(m * (ad - g) + c * vd)
        self._sat_v = False
        if f_up < self._tmin_total:
            f_up = self._tmin_total
            self._sat_v = True
        elif f_up > self._tmax_total:
            f_up = self._tmax_total
            self._sat_v = True
        fh = math.hypot(fn, fe)
        fh_max = min(f_up * self._tan_tilt, math.sqrt(max(self._tmax_total**2 - f_up**2, 0.0)))
        self._sat_h = False
        if fh > fh_max:
            f = fh_max / fh
            fn, fe = fn * f, fe * f
            self._sat_h = True
        return fn, fe, -f_up

    def _attitude_setpoint(
        self,
        fn: float,
        fe: float,
        fd: float,
        vel: _Vec3,
        quat: _Quat,
        rates: _Vec3,
    ) -> tuple[float, tuple[float, float, float, float]]:
        """Step 4: the attitude setpoint from b3 and yaw (Lee et al. 2010), and the
        collective on the current body axis (governed for an intruder)."""
        af, dt = self._af, self._dt
        qw, qx, qy, qz = quat
        fnorm = math.sqrt(fn * fn + fe * fe + fd * fd)
        b3n, b3e, b3d = -fn / fnorm, -fe / fnorm, -fd / fnorm
        if self._sp_yaw_rate is not None:
            rate = min(max(self._sp_yaw_rate, -af.max_yaw_rate_rad_s), af.max_yaw_rate_rad_s)
            self._sp_yaw = math.remainder(self._sp_yaw + rate * dt, math.tau)
        cy, sy = math.cos(self._sp_yaw), math.sin(self._sp_yaw)
        # b2 = b3 x b1c, b1c = (cy, sy, 0)
        b2n, b2e, b2d = -b3d * sy, b3d * cy, b3n * sy - b3e * cy
        inv = 1.0 / math.sqrt(b2n * b2n + b2e * b2e + b2d * b2d)
        b2n, b2e, b2d = b2n * inv, b2e * inv, b2d * inv
        b1n = b2e * b3d - b2d * b3e
        b1e = b2d * b3n - b2n * b3d
        b1d = b2n * b3e - b2e * b3n
        q_des = quat_from_columns(b1n, b1e, b1d, b2n, b2e, b2d, b3n, b3e, b3d)
        # collective on the current body z axis: T = -F . b3(q)
        r13 = 2.0 * (qx * qz + qw * qy)
        r23 = 2.0 * (qy * qz - qw * qx)
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
        total = -(fn * r13 + fe * r23 + fd * r33)
        tlo, thi = self._tmin_total, self._tmax_total
        total = tlo if total < tlo else (thi if total > thi else total)
        beh = self._behaviour
        if beh is not None and not self._bf.on_ground:
            total = govern_collective(
                total,
                self._thrust_total_n,
                (vel[0], vel[1], vel[2]),
                (qw, qx, qy, qz),
                (rates[0], rates[1]),
                af,
                beh.max_acc_h_m_s2,
                beh.max_acc_v_m_s2,
            )
        return total, q_des

    def _rate_torques(
        self,
        q_des: tuple[float, float, float, float],
        quat: _Quat,
        rates: _Vec3,
    ) -> tuple[float, float, float]:
        """Steps 5-6: attitude error q* (x) q_d -> rate setpoint -> torques with the
        gyroscopic feed-forward."""
        af, p = self._af, self._af.params
        dw, dx, dy, dz = q_des
        qw, qx, qy, qz = quat
        wx, wy, wz = rates
        ew = qw * dw + qx * dx + qy * dy + qz * dz
        ex = qw * dx - qx * dw - qy * dz + qz * dy
        ey = qw * dy + qx * dz - qy * dw - qz * dx
        ez = qw * dz - qx * dy + qy * dx - qz * dw
        if ew < 0.0:
            ex, ey, ez = -ex, -ey, -ez
        rmax = af.max_rate_rad_s
        ymax = af.max_yaw_rate_rad_s
        wsx = 2.0 * af.att_p_1_s * ex
        wsy = 2.0 * af.att_p_1_s * ey
        yaw_ff = self._sp_yaw_rate if self._sp_yaw_rate is not None else 0.0
        wsz = 2.0 * af.yaw_p_1_s * ez + yaw_ff
        wsx = -rmax if wsx < -rmax else (rmax if wsx > rmax else wsx)
        wsy = -rmax if wsy < -rmax else (rmax if wsy > rmax else wsy)
        wsz = -ymax if wsz < -ymax else (ymax if wsz > ymax else wsz)
        ix, iy, iz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2
        hx, hy, hz = ix * wx, iy * wy, iz * wz
        tx = ix * af.rate_p_1_s * (wsx - wx) + (wy * hz - wz * hy)
        ty = iy * af.rate_p_1_s * (wsy - wy) + (wz * hx - wx * hz)
        tz = iz * af.yaw_rate_p_1_s * (wsz - wz) + (wx * hy - wy * hx)
        return tx, ty, tz

    def _mix(
        self, total: float, tx: float, ty: float, tz: float
    ) -> tuple[float, float, float, float]:
        ell = self._ell
        k = self._af.params.yaw_torque_per_thrust_m
        tmax = self._tmax_motor
        rx = tx / (4.0 * ell)
        ry = ty / (4.0 * ell)
        rz = tz / (4.0 * k) if k > 0 else 0.0
        # differential parts per motor (signs of vehicle_sim.airframe)
        d0, d1, d2, d3 = -rx + ry, rx - ry, rx + ry, -rx - ry
        y0, y1, y2, y3 = rz, rz, -rz, -rz
        e0, e1, e2, e3 = d0 + y0, d1 + y1, d2 + y2, d3 + y3
        span = max(e0, e1, e2, e3) - min(e0, e1, e2, e3)
        if span > tmax:
            # drop yaw first, then scale roll/pitch to fit the motor range
            e0, e1, e2, e3 = d0, d1, d2, d3
            span = max(e0, e1, e2, e3) - min(e0, e1, e2, e3)
            if span > tmax:
                f = tmax / span
                e0, e1, e2, e3 = e0 * f, e1 * f, e2 * f, e3 * f
        lo = -min(e0, e1, e2, e3)
        hi = tmax - max(e0, e1, e2, e3)
        cbase = min(max(0.25 * total, lo), hi)
        return (cbase + e0, cbase + e1, cbase + e2, cbase + e3)
